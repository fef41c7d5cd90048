// Weight import end to end: Python creates randomly initialised torchvision ResNets (and a fake
// checkpoint of the original implementation), scripts/import_weights.py converts them and runs
// its PyTorch reference forward pass, and the C++ forward pass must agree to 1e-4.
// One Python process for all cases, in one test (each process costs seconds just to import
// torch). Skipped with a message when /usr/bin/python3 or torchvision is missing.

#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#include "core/model/descriptor_model.h"
#include "gtest/gtest.h"

namespace don::model {
namespace {

constexpr int kWidth = 64;
constexpr int kHeight = 48;
constexpr int kSkipCode = 77;

constexpr char kGenerator[] = R"PY(
import sys
out, scripts = sys.argv[1], sys.argv[2]
try:
    import torch, torchvision
except ImportError as e:
    print("missing:", e)
    sys.exit(77)
sys.path.insert(0, scripts)
import import_weights as iw

torch.manual_seed(0)
def randomize_batchnorm(net):
    with torch.no_grad():
        for m in net.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.weight.uniform_(0.5, 1.5); m.bias.uniform_(-0.2, 0.2)
                m.running_mean.uniform_(-0.2, 0.2); m.running_var.uniform_(0.5, 1.5)
                m.num_batches_tracked.fill_(7)

image = torch.randint(0, 256, (48, 64, 3), dtype=torch.uint8)
open(f"{out}/image.u8", "wb").write(image.numpy().tobytes())
check = ["--check-image", f"{out}/image.u8", "--check-size", "64x48"]

r18 = torchvision.models.resnet18(); randomize_batchnorm(r18)
torch.save(r18.state_dict(), f"{out}/torchvision_r18.pth")
iw.main([f"{out}/torchvision_r18.pth", f"{out}/torchvision_r18.pt", "--descriptor-dim", "3",
         "--seed", "5", "--check-output", f"{out}/torchvision_r18.f32"] + check)
iw.main([f"{out}/torchvision_r18.pth", f"{out}/torchvision_r18_tv_unit.pt", "--descriptor-dim",
         "5", "--dilation", "torchvision", "--normalize-descriptors",
         "--check-output", f"{out}/torchvision_r18_tv_unit.f32"] + check)

# The original implementation's ResNet34-8s: torchvision names under `_fcn.resnet34_8s.`, `fc` a
# 1x1 convolution to D, saved by an old PyTorch without num_batches_tracked.
r34 = torchvision.models.resnet34(); randomize_batchnorm(r34)
r34.fc = torch.nn.Conv2d(512, 4, kernel_size=1)
torch.nn.init.normal_(r34.fc.weight, 0.0, 0.005); torch.nn.init.uniform_(r34.fc.bias, -0.5, 0.5)
original = {"_fcn.resnet34_8s." + k: v for k, v in r34.state_dict().items()
            if not k.endswith("num_batches_tracked")}
torch.save(original, f"{out}/original_r34.pth")
iw.main([f"{out}/original_r34.pth", f"{out}/original_r34.pt",
         "--check-output", f"{out}/original_r34.f32"] + check)
)PY";

std::vector<char> ReadBytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::vector<char>((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

class WeightImportTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    if (access("/usr/bin/python3", X_OK) != 0) {
      skip_reason_ = new std::string("/usr/bin/python3 not found");
      return;
    }
    std::string pattern = ::testing::TempDir() + "/weight_import_XXXXXX";
    std::vector<char> buffer(pattern.begin(), pattern.end());
    buffer.push_back('\0');
    dir_ = new std::string(mkdtemp(buffer.data()));
    const std::string script = *dir_ + "/generate.py";
    std::ofstream(script) << kGenerator;
    const std::string command = "/usr/bin/python3 " + script + " " + *dir_ + " " +
                                std::string(DON_SOURCE_DIR) + "/scripts > " + *dir_ +
                                "/log.txt 2>&1";
    const int status = std::system(command.c_str());
    const int code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    const std::vector<char> log = ReadBytes(*dir_ + "/log.txt");
    log_ = new std::string(log.begin(), log.end());
    if (code == kSkipCode) skip_reason_ = new std::string("torchvision missing: " + *log_);
    generator_exit_code_ = code;
  }

  static void TearDownTestSuite() {
    if (dir_ != nullptr) {
      const std::string command = "rm -rf '" + *dir_ + "'";
      (void)std::system(command.c_str());
    }
  }

  void SetUp() override {
    if (skip_reason_ != nullptr) GTEST_SKIP() << *skip_reason_;
    ASSERT_EQ(generator_exit_code_, 0) << "generator failed:\n" << *log_;
  }

  // Loads `name`.pt in C++, runs it on the shared image and compares with `name`.f32.
  void ExpectCppMatchesPython(const std::string& name, int expected_dim) {
    // fp32: the comparison with PyTorch's float32 forward pass is to 1e-4.
    auto model = DescriptorModel::Load(*dir_ + "/" + name + ".pt", 2, "cpu", Precision::kFp32);
    ASSERT_TRUE(model.ok()) << model.status();
    ASSERT_EQ((*model)->descriptor_dim(), expected_dim);
    const std::vector<char> pixels = ReadBytes(*dir_ + "/image.u8");
    ASSERT_EQ(pixels.size(), static_cast<size_t>(kWidth * kHeight * 3));
    const cv::Mat rgb = cv::Mat(kHeight, kWidth, CV_8UC3, const_cast<char*>(pixels.data())).clone();
    auto descriptors = (*model)->Compute(rgb);
    ASSERT_TRUE(descriptors.ok()) << descriptors.status();

    const std::vector<char> reference_bytes = ReadBytes(*dir_ + "/" + name + ".f32");
    ASSERT_EQ(reference_bytes.size(), sizeof(float) * kWidth * kHeight * expected_dim);
    const cv::Mat reference(kHeight, kWidth, CV_32FC(expected_dim),
                            const_cast<char*>(reference_bytes.data()));
    const double max_difference =
        cv::norm(descriptors->reshape(1), reference.reshape(1), cv::NORM_INF);
    const double max_value = cv::norm(reference.reshape(1), cv::NORM_INF);
    cv::Scalar mean, stddev;
    cv::meanStdDev(reference.reshape(1), mean, stddev);
    std::printf("%s: max |C++ - PyTorch| = %.3g, max |PyTorch| = %.3g, std = %.3g\n", name.c_str(),
                max_difference, max_value, stddev[0]);
    EXPECT_LE(max_difference, 1e-4) << name << ": max |C++ - PyTorch| = " << max_difference
                                    << " (max |PyTorch| = " << max_value << ")";
    EXPECT_GT(stddev[0], 1e-3) << name << ": reference output is nearly constant";
  }

  static inline std::string* dir_ = nullptr;
  static inline std::string* skip_reason_ = nullptr;
  static inline std::string* log_ = nullptr;
  static inline int generator_exit_code_ = -1;
};

// One test (ctest runs every test in its own process, and the Python fixtures cost seconds).
TEST_F(WeightImportTest, CppForwardMatchesPyTorchForImportedWeights) {
  {
    SCOPED_TRACE("torchvision ResNet-18 state dict, D = 3");
    ExpectCppMatchesPython("torchvision_r18", 3);
  }
  {
    SCOPED_TRACE("torchvision ResNet-18, torchvision dilation scheme, unit descriptors, D = 5");
    ExpectCppMatchesPython("torchvision_r18_tv_unit", 5);
  }
  {
    SCOPED_TRACE("original implementation ResNet34-8s checkpoint, D = 4");
    ExpectCppMatchesPython("original_r34", 4);
  }
}

}  // namespace
}  // namespace don::model
