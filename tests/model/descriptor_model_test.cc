#include "core/model/descriptor_model.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "core/model/best_match.h"
#include "core/model/descriptor_net.h"
#include "gtest/gtest.h"

namespace don::model {
namespace {

// Tiny and fast: ResNet-18, D = 3, 64x48 images.
ModelConfig TinyConfig() {
  ModelConfig config;
  config.backbone = Backbone::kResNet18;
  config.descriptor_dim = 3;
  config.num_threads = 2;
  config.seed = 7;
  return config;
}

cv::Mat RandomImage(int width, int height, uint64_t seed) {
  cv::Mat rgb(height, width, CV_8UC3);
  cv::RNG rng(seed);
  rng.fill(rgb, cv::RNG::UNIFORM, 0, 256);
  return rgb;
}

double MaxAbsDifference(const cv::Mat& a, const cv::Mat& b) {
  return cv::norm(a.reshape(1), b.reshape(1), cv::NORM_INF);
}

std::string TempPath(const std::string& name) { return ::testing::TempDir() + "/" + name; }

TEST(DescriptorModelTest, ComputesDescriptorImageOfInputSize) {
  auto model = DescriptorModel::Create(TinyConfig());
  ASSERT_TRUE(model.ok()) << model.status();
  const auto descriptors = (*model)->Compute(RandomImage(64, 48, 1));
  ASSERT_TRUE(descriptors.ok()) << descriptors.status();
  EXPECT_EQ(descriptors->type(), CV_32FC3);
  EXPECT_EQ(descriptors->size(), cv::Size(64, 48));
  // Random init is not degenerate: descriptors vary over the image.
  cv::Scalar mean, stddev;
  cv::meanStdDev(*descriptors, mean, stddev);
  EXPECT_GT(stddev[0] + stddev[1] + stddev[2], 1e-4);
  EXPECT_TRUE(cv::checkRange(*descriptors));
}

TEST(DescriptorModelTest, SameSeedSameNetworkAndDeterministicInference) {
  auto a = DescriptorModel::Create(TinyConfig());
  auto b = DescriptorModel::Create(TinyConfig());
  ASSERT_TRUE(a.ok() && b.ok());
  const cv::Mat image = RandomImage(64, 48, 2);
  const cv::Mat da = (*a)->Compute(image).value();
  const cv::Mat db = (*b)->Compute(image).value();
  EXPECT_EQ(MaxAbsDifference(da, db), 0.0);
  EXPECT_EQ(MaxAbsDifference(da, (*a)->Compute(image).value()), 0.0);
}

TEST(DescriptorModelTest, NormalizedDescriptorsHaveUnitLength) {
  ModelConfig config = TinyConfig();
  config.normalize_descriptors = true;
  config.descriptor_dim = 4;
  auto model = DescriptorModel::Create(config);
  ASSERT_TRUE(model.ok()) << model.status();
  const cv::Mat descriptors = (*model)->Compute(RandomImage(40, 24, 3)).value();
  ASSERT_EQ(descriptors.channels(), 4);
  for (int v = 0; v < descriptors.rows; v += 5) {
    for (int u = 0; u < descriptors.cols; u += 7) {
      const std::vector<float> d = DescriptorAt(descriptors, u, v).value();
      EXPECT_NEAR(std::hypot(std::hypot(d[0], d[1]), std::hypot(d[2], d[3])), 1.0, 1e-5);
    }
  }
}

TEST(DescriptorModelTest, SaveAndLoadReproduceTheNetwork) {
  ModelConfig config = TinyConfig();
  config.dilation = DilationScheme::kTorchvision;
  auto model = DescriptorModel::Create(config);
  ASSERT_TRUE(model.ok()) << model.status();
  const std::string path = TempPath("descriptor_model_test_roundtrip.pt");
  ASSERT_TRUE((*model)->Save(path).ok());
  auto loaded = DescriptorModel::Load(path, 2);
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  EXPECT_EQ((*loaded)->config().backbone, Backbone::kResNet18);
  EXPECT_EQ((*loaded)->config().dilation, DilationScheme::kTorchvision);
  EXPECT_EQ((*loaded)->descriptor_dim(), 3);
  EXPECT_FLOAT_EQ((*loaded)->config().image_std[2], 0.3188f);
  const cv::Mat image = RandomImage(64, 48, 4);
  EXPECT_EQ(MaxAbsDifference((*model)->Compute(image).value(), (*loaded)->Compute(image).value()),
            0.0);
  std::remove(path.c_str());
}

TEST(DescriptorModelTest, DilationSchemesGiveDifferentNetworks) {
  ModelConfig torchvision = TinyConfig();
  torchvision.dilation = DilationScheme::kTorchvision;
  const cv::Mat image = RandomImage(64, 48, 5);
  const cv::Mat every = DescriptorModel::Create(TinyConfig()).value()->Compute(image).value();
  const cv::Mat first = DescriptorModel::Create(torchvision).value()->Compute(image).value();
  EXPECT_GT(MaxAbsDifference(every, first), 1e-6);
}

TEST(DescriptorModelTest, RejectsBadImagesNamingValues) {
  auto model = DescriptorModel::Create(TinyConfig());
  ASSERT_TRUE(model.ok());
  auto empty = (*model)->Compute(cv::Mat());
  EXPECT_EQ(empty.status().code(), absl::StatusCode::kInvalidArgument);
  auto gray = (*model)->Compute(cv::Mat::zeros(48, 64, CV_8UC1));
  ASSERT_EQ(gray.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(gray.status().message().find("1 channels"), std::string::npos) << gray.status();
  auto floats = (*model)->Compute(cv::Mat::zeros(48, 64, CV_32FC3));
  EXPECT_EQ(floats.status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(DescriptorModelTest, ComputeBatchEqualsComputeOfEachImage) {
  for (const Precision precision : {Precision::kFp32, Precision::kBf16}) {
    ModelConfig config = TinyConfig();
    config.precision = precision;
    auto model = DescriptorModel::Create(config);
    ASSERT_TRUE(model.ok()) << model.status();
    // The third image is a view into a wider one (not continuous).
    const cv::Mat wide = RandomImage(80, 48, 13);
    const std::vector<cv::Mat> images = {RandomImage(64, 48, 11), RandomImage(64, 48, 12),
                                         wide(cv::Rect(8, 0, 64, 48))};
    ASSERT_FALSE(images[2].isContinuous());
    const auto batch = (*model)->ComputeBatch(images);
    ASSERT_TRUE(batch.ok()) << batch.status();
    ASSERT_EQ(batch->size(), images.size());
    for (size_t i = 0; i < images.size(); ++i) {
      const cv::Mat alone = (*model)->Compute(images[i]).value();
      ASSERT_EQ((*batch)[i].size(), alone.size());
      ASSERT_EQ((*batch)[i].type(), alone.type());
      const double scale = cv::norm(alone.reshape(1), cv::NORM_INF);
      EXPECT_LE(MaxAbsDifference((*batch)[i], alone), 1e-4 * std::max(1.0, scale))
          << "image " << i << " precision " << static_cast<int>(precision);
    }
    // Different images give different descriptors (the batch is not one image repeated).
    EXPECT_GT(MaxAbsDifference((*batch)[0], (*batch)[1]), 1e-6);
  }
}

TEST(DescriptorModelTest, ComputeBatchRejectsMixedSizesAndBadImages) {
  auto model = DescriptorModel::Create(TinyConfig());
  ASSERT_TRUE(model.ok());
  EXPECT_EQ((*model)->ComputeBatch({}).status().code(), absl::StatusCode::kInvalidArgument);
  const auto mixed = (*model)->ComputeBatch({RandomImage(64, 48, 1), RandomImage(32, 24, 2)});
  ASSERT_EQ(mixed.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(mixed.status().message().find("images[1] is 32x24 but images[0] is 64x48"),
            std::string::npos)
      << mixed.status();
  const auto gray = (*model)->ComputeBatch({RandomImage(64, 48, 1), cv::Mat::zeros(48, 64, CV_8UC1)});
  ASSERT_EQ(gray.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(gray.status().message().find("images[1]: image has 1 channels"), std::string::npos)
      << gray.status();
}

TEST(DescriptorModelTest, RejectsBadConfigsAndFiles) {
  ModelConfig config = TinyConfig();
  config.descriptor_dim = 0;
  auto bad_dim = DescriptorModel::Create(config);
  ASSERT_EQ(bad_dim.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(bad_dim.status().message().find("descriptor_dim 0"), std::string::npos);
  config = TinyConfig();
  config.image_std[1] = 0;
  EXPECT_EQ(DescriptorModel::Create(config).status().code(), absl::StatusCode::kInvalidArgument);

  EXPECT_EQ(DescriptorModel::Load(TempPath("does_not_exist.pt")).status().code(),
            absl::StatusCode::kNotFound);
  const std::string garbage = TempPath("descriptor_model_test_garbage.pt");
  FILE* f = std::fopen(garbage.c_str(), "wb");
  std::fputs("not a weight file", f);
  std::fclose(f);
  EXPECT_EQ(DescriptorModel::Load(garbage).status().code(), absl::StatusCode::kInvalidArgument);
  std::remove(garbage.c_str());
}

// The device option: names are checked, "cpu" always works, and a CUDA device is refused with a
// clear message where this LibTorch has none (this machine); with a GPU it must work.
TEST(DescriptorModelTest, DeviceOptionIsCheckedAndCudaNeedsAGpu) {
  EXPECT_TRUE(ValidateDeviceName("cpu").ok());
  EXPECT_TRUE(ValidateDeviceName("cuda").ok());
  EXPECT_TRUE(ValidateDeviceName("cuda:1").ok());
  for (const char* bad : {"gpu", "cuda:", "cuda:-1", "CPU", ""}) {
    const absl::Status status = ValidateDeviceName(bad);
    EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument) << bad;
    EXPECT_NE(status.message().find(std::string("'") + bad + "'"), std::string::npos) << status;
  }
  ModelConfig config = TinyConfig();
  config.device = "gpu";
  EXPECT_EQ(DescriptorModel::Create(config).status().code(), absl::StatusCode::kInvalidArgument);
  config.device = "cpu";
  ASSERT_TRUE(DescriptorModel::Create(config).ok());
  config.device = "cuda";
  auto on_cuda = DescriptorModel::Create(config);
  const absl::Status available = CheckDeviceAvailable("cuda");
  if (!available.ok()) {
    EXPECT_EQ(available.code(), absl::StatusCode::kFailedPrecondition);
    EXPECT_EQ(on_cuda.status().code(), absl::StatusCode::kFailedPrecondition);
    EXPECT_NE(on_cuda.status().message().find("'cuda'"), std::string::npos) << on_cuda.status();
    EXPECT_NE(on_cuda.status().message().find("CUDA"), std::string::npos) << on_cuda.status();
  } else {
    // A GPU build: CPU and GPU give the same descriptors, and the saved file loads on the CPU.
    ASSERT_TRUE(on_cuda.ok()) << on_cuda.status();
    const std::string path = TempPath("cuda_model.pt");
    ASSERT_TRUE((*on_cuda)->Save(path).ok());
    auto on_cpu = DescriptorModel::Load(path, 1, "cpu");
    ASSERT_TRUE(on_cpu.ok()) << on_cpu.status();
    const cv::Mat rgb = RandomImage(64, 48, 3);
    EXPECT_LT(MaxAbsDifference((*on_cuda)->Compute(rgb).value(), (*on_cpu)->Compute(rgb).value()),
              1e-3);
  }
  EXPECT_EQ(DescriptorModel::Load("/nonexistent.pt", 1, "gpu").status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(ModelConfigTest, PrecisionNamesAndFallback) {
  EXPECT_EQ(ParsePrecision("bf16").value(), Precision::kBf16);
  EXPECT_EQ(ParsePrecision(PrecisionName(Precision::kFp32)).value(), Precision::kFp32);
  EXPECT_EQ(ParsePrecision("fp16").status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(EffectivePrecision(Precision::kFp32, "cpu"), Precision::kFp32);
  EXPECT_EQ(EffectivePrecision(Precision::kBf16, "cpu"),
            CpuSupportsBf16() ? Precision::kBf16 : Precision::kFp32);
}

// bf16 runs the network in bfloat16 (8 significant bits) but returns float32 descriptors close
// to fp32's; both load the same float32 weight file.
TEST(DescriptorModelTest, Bf16DescriptorsAreFloatAndCloseToFp32) {
  for (Decoder decoder : {Decoder::kDilated8, Decoder::kFpn}) {
    ModelConfig config = TinyConfig();
    config.decoder = decoder;
    config.fpn_channels = 16;
    config.descriptor_dim = 8;
    config.normalize_descriptors = true;
    config.precision = Precision::kFp32;
    auto fp32 = DescriptorModel::Create(config);
    ASSERT_TRUE(fp32.ok()) << fp32.status();
    EXPECT_EQ((*fp32)->config().precision, Precision::kFp32);
    const std::string path = TempPath("descriptor_model_test_bf16.pt");
    ASSERT_TRUE((*fp32)->Save(path).ok());
    auto bf16 = DescriptorModel::Load(path, 2, "cpu", Precision::kBf16);
    ASSERT_TRUE(bf16.ok()) << bf16.status();
    EXPECT_EQ((*bf16)->config().precision, EffectivePrecision(Precision::kBf16, "cpu"));
    const cv::Mat image = RandomImage(64, 48, 11);
    const cv::Mat a = (*fp32)->Compute(image).value();
    const cv::Mat b = (*bf16)->Compute(image).value();
    ASSERT_EQ(b.type(), CV_32FC(8));
    // Unit descriptors: the mean cosine between the two precisions' descriptors.
    double cosine = 0;
    for (int v = 0; v < a.rows; ++v) {
      for (int u = 0; u < a.cols; ++u) {
        const std::vector<float> x = DescriptorAt(a, u, v).value(), y = DescriptorAt(b, u, v).value();
        for (int d = 0; d < 8; ++d) cosine += x[d] * y[d];
      }
    }
    cosine /= a.rows * a.cols;
    EXPECT_GT(cosine, 0.98) << DecoderName(decoder);
    // Saving a bf16 model writes the same float32 weights.
    ASSERT_TRUE((*bf16)->Save(path).ok());
    auto reloaded = DescriptorModel::Load(path, 2, "cpu", Precision::kFp32);
    ASSERT_TRUE(reloaded.ok()) << reloaded.status();
    EXPECT_EQ(MaxAbsDifference(a, (*reloaded)->Compute(image).value()), 0.0);
    std::remove(path.c_str());
  }
}

TEST(ModelConfigTest, NamesRoundTrip) {
  EXPECT_EQ(ParseBackbone(BackboneName(Backbone::kResNet34)).value(), Backbone::kResNet34);
  EXPECT_EQ(ParseBackbone("resnet18").value(), Backbone::kResNet18);
  EXPECT_FALSE(ParseBackbone("resnet50").ok());
  EXPECT_EQ(ParseDilationScheme("torchvision").value(), DilationScheme::kTorchvision);
  EXPECT_FALSE(ParseDilationScheme("none").ok());
}

}  // namespace
}  // namespace don::model

namespace don::model {
namespace {

TEST(DescriptorModelFpnTest, FpnDecoderComputesFullSizeDescriptorsAndRoundTrips) {
  ModelConfig config = TinyConfig();
  config.decoder = Decoder::kFpn;
  config.fpn_channels = 16;
  config.descriptor_dim = 5;
  auto model = DescriptorModel::Create(config);
  ASSERT_TRUE(model.ok()) << model.status();
  const cv::Mat image = RandomImage(80, 60, 9);  // not a multiple of 32: the decoder resizes
  auto descriptors = (*model)->Compute(image);
  ASSERT_TRUE(descriptors.ok()) << descriptors.status();
  EXPECT_EQ(descriptors->cols, 80);
  EXPECT_EQ(descriptors->rows, 60);
  EXPECT_EQ(descriptors->channels(), 5);
  const std::string path = TempPath("descriptor_model_test_fpn.pt");
  ASSERT_TRUE((*model)->Save(path).ok());
  auto loaded = DescriptorModel::Load(path, 2);
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  EXPECT_EQ((*loaded)->config().decoder, Decoder::kFpn);
  EXPECT_EQ((*loaded)->config().fpn_channels, 16);
  EXPECT_EQ(MaxAbsDifference(*descriptors, (*loaded)->Compute(image).value()), 0.0);
  // The paper's dilated network is a different architecture of the same backbone.
  EXPECT_EQ(ParseDecoder("dilated8").value(), Decoder::kDilated8);
  EXPECT_EQ(ParseDecoder("unet").status().code(), absl::StatusCode::kInvalidArgument);
  std::remove(path.c_str());
}

}  // namespace
}  // namespace don::model

namespace don::model {
namespace {

// Where cell (1, k) of a stride-`stride` map of an image `width` wide lands in the upsampled
// map: the centroid of its weights along the cell's row, in pixels.
double CellCentre(int k, int stride, int width, Upsampling upsampling) {
  const int64_t cells = (width + stride - 1) / stride;
  torch::Tensor coarse = torch::zeros({1, 1, 3, cells});
  coarse.index_put_({0, 0, 1, k}, 1.0f);
  torch::Tensor fine;
  if (upsampling == Upsampling::kAligned) {
    fine = UpsampleAligned(coarse, stride, 3 * stride, width);
  } else {
    fine = torch::nn::functional::interpolate(
        coarse, torch::nn::functional::InterpolateFuncOptions()
                    .size(std::vector<int64_t>{3 * stride, width})
                    .mode(torch::kBilinear)
                    .align_corners(true));
  }
  EXPECT_EQ(fine.size(3), width);
  const torch::Tensor row = fine.index({0, 0, stride}).to(torch::kDouble);
  const torch::Tensor x = torch::arange(width, torch::kDouble);
  return (row * x).sum().item<double>() / row.sum().item<double>();
}

// Cell k of a stride-s map belongs to pixel s * k. Aligned: it lands at the same offset from
// s * k for every k and image width (what a crop at a random place, or a whole image of
// another size, needs). Corners (align_corners): the offset drifts across the image, by a
// different amount at each width.
TEST(UpsamplingTest, AlignedCellsKeepTheirOffsetAtEveryPlaceAndImageSize) {
  for (int width : {160, 320}) {
    for (int k : {1, 10, width / 8 - 2}) {
      EXPECT_NEAR(CellCentre(k, 4, width, Upsampling::kAligned) - 4 * k, 1.5, 1e-6)
          << "width " << width << " cell " << k;
      EXPECT_NEAR(CellCentre(k, 8, width, Upsampling::kAligned) - 8 * k, 3.5, 1e-6)
          << "stride 8, width " << width << " cell " << k;
    }
  }
  // align_corners: cell 38 of 40 (160 px) lands 2.9 px past 4k, of 80 (320 px) 1.4 px past.
  EXPECT_NEAR(CellCentre(38, 4, 160, Upsampling::kCorners) - 152, 2.92, 0.1);
  EXPECT_NEAR(CellCentre(38, 4, 320, Upsampling::kCorners) - 152, 1.44, 0.1);
  EXPECT_NEAR(CellCentre(1, 4, 160, Upsampling::kCorners) - 4, 0.08, 0.1);
}

TEST(UpsamplingTest, NamesRoundTripAndModelFilesKeepIt) {
  EXPECT_EQ(ParseUpsampling(UpsamplingName(Upsampling::kAligned)).value(), Upsampling::kAligned);
  EXPECT_EQ(ParseUpsampling("corners").value(), Upsampling::kCorners);
  EXPECT_EQ(ParseUpsampling("nearest").status().code(), absl::StatusCode::kInvalidArgument);
  ModelConfig config = TinyConfig();
  config.decoder = Decoder::kFpn;
  config.fpn_channels = 16;
  config.descriptor_dim = 4;
  config.upsampling = Upsampling::kAligned;
  auto model = DescriptorModel::Create(config);
  ASSERT_TRUE(model.ok()) << model.status();
  const cv::Mat image = RandomImage(80, 60, 3);
  const cv::Mat aligned = (*model)->Compute(image).value();
  EXPECT_EQ(aligned.cols, 80);
  EXPECT_EQ(aligned.rows, 60);
  const std::string path = TempPath("descriptor_model_test_aligned.pt");
  ASSERT_TRUE((*model)->Save(path).ok());
  auto loaded = DescriptorModel::Load(path, 2);
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  EXPECT_EQ((*loaded)->config().upsampling, Upsampling::kAligned);
  EXPECT_EQ(MaxAbsDifference(aligned, (*loaded)->Compute(image).value()), 0.0);
  std::remove(path.c_str());
}

}  // namespace
}  // namespace don::model
