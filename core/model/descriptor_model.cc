#include "core/model/descriptor_model.h"

#include <algorithm>
#include <thread>
#include <utility>

#include "absl/strings/str_cat.h"
#include "core/model/descriptor_net.h"

namespace don::model {
namespace {

void SetThreads(int num_threads) {
  const int threads = num_threads > 0
                          ? num_threads
                          : std::max(1, static_cast<int>(std::thread::hardware_concurrency()));
  torch::set_num_threads(threads);
}

}  // namespace

absl::Status CheckDeviceAvailable(const std::string& device) {
  return ResolveDevice(device).status();
}

struct DescriptorModel::Impl {
  Impl(DescriptorNet network, torch::Device on)
      : net(std::move(network)), config(net->config()), device(on) {}
  DescriptorNet net;
  ModelConfig config;
  torch::Device device;
};

DescriptorModel::DescriptorModel(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
DescriptorModel::~DescriptorModel() = default;

const ModelConfig& DescriptorModel::config() const { return impl_->config; }

absl::StatusOr<std::unique_ptr<DescriptorModel>> DescriptorModel::Create(
    const ModelConfig& config) {
  absl::Status valid = ValidateModelConfig(config);
  if (!valid.ok()) return valid;
  try {
    absl::StatusOr<torch::Device> device = ResolveDevice(config.device);
    if (!device.ok()) return device.status();
    SetThreads(config.num_threads);
    torch::manual_seed(config.seed);
    DescriptorNet net(config);
    net->eval();
    net->to(*device);
    auto impl = std::make_unique<Impl>(net, *device);
    impl->config.device = config.device;
    return std::unique_ptr<DescriptorModel>(new DescriptorModel(std::move(impl)));
  } catch (const c10::Error& e) {
    return absl::InternalError(
        absl::StrCat("building the descriptor network failed: ", e.what_without_backtrace()));
  }
}

absl::StatusOr<std::unique_ptr<DescriptorModel>> DescriptorModel::Load(const std::string& path,
                                                                       int num_threads,
                                                                       const std::string& device,
                                                                       Precision precision) {
  if (num_threads < 0) {
    return absl::InvalidArgumentError(absl::StrCat("num_threads ", num_threads, " is negative"));
  }
  absl::StatusOr<torch::Device> on = ResolveDevice(device);
  if (!on.ok()) return on.status();
  SetThreads(num_threads);
  auto net = LoadDescriptorNet(path);
  if (!net.ok()) return net.status();
  (*net)->eval();
  try {
    (*net)->SetPrecision(precision);
    (*net)->to(*on);
  } catch (const c10::Error& e) {
    return absl::InternalError(absl::StrCat("moving ", path, " to ", device, " failed: ",
                                            e.what_without_backtrace()));
  }
  auto impl = std::make_unique<Impl>(*net, *on);
  impl->config.num_threads = num_threads;
  impl->config.device = device;
  impl->config.precision = (*net)->config().precision;
  return std::unique_ptr<DescriptorModel>(new DescriptorModel(std::move(impl)));
}

absl::Status DescriptorModel::Save(const std::string& path) const {
  return SaveDescriptorNet(impl_->net, path);
}

absl::Status CheckRgbImage(const cv::Mat& rgb) {
  if (rgb.empty()) return absl::InvalidArgumentError("image is empty");
  if (rgb.type() != CV_8UC3 || rgb.dims != 2) {
    return absl::InvalidArgumentError(
        absl::StrCat("image has ", rgb.channels(), " channels of OpenCV depth ", rgb.depth(),
                     " (type ", rgb.type(), "), expected 8-bit RGB CV_8UC3 (type ", CV_8UC3, ")"));
  }
  return absl::OkStatus();
}

absl::StatusOr<cv::Mat> DescriptorModel::Compute(const cv::Mat& rgb) const {
  absl::StatusOr<std::vector<cv::Mat>> described = ComputeBatch({rgb});
  if (!described.ok()) return described.status();
  return std::move(described->front());
}

absl::StatusOr<std::vector<cv::Mat>> DescriptorModel::ComputeBatch(
    const std::vector<cv::Mat>& rgbs) const {
  if (rgbs.empty()) return absl::InvalidArgumentError("no images to describe");
  for (size_t i = 0; i < rgbs.size(); ++i) {
    if (absl::Status valid = CheckRgbImage(rgbs[i]); !valid.ok()) {
      if (rgbs.size() == 1) return valid;
      return absl::InvalidArgumentError(absl::StrCat("images[", i, "]: ", valid.message()));
    }
    if (rgbs[i].size() != rgbs[0].size()) {
      return absl::InvalidArgumentError(absl::StrCat(
          "images[", i, "] is ", rgbs[i].cols, "x", rgbs[i].rows, " but images[0] is ",
          rgbs[0].cols, "x", rgbs[0].rows, "; a batch holds images of one size"));
    }
  }
  const int64_t count = static_cast<int64_t>(rgbs.size());
  const int height = rgbs[0].rows;
  const int width = rgbs[0].cols;
  const int dim = impl_->config.descriptor_dim;
  std::vector<cv::Mat> descriptors;
  try {
    c10::InferenceMode inference;
    torch::Tensor pixels;
    if (count == 1 && rgbs[0].isContinuous()) {
      pixels = torch::from_blob(const_cast<uint8_t*>(rgbs[0].ptr<uint8_t>()),
                                {1, height, width, 3}, torch::kUInt8);
    } else {
      pixels = torch::empty({count, height, width, 3}, torch::kUInt8);
      for (int64_t i = 0; i < count; ++i) {
        cv::Mat slot(height, width, CV_8UC3, pixels[i].data_ptr<uint8_t>());
        rgbs[i].copyTo(slot);
      }
    }
    const torch::Tensor output =
        impl_->net->forward(impl_->net->NormalizeImages(pixels.to(impl_->device)))
            .permute({0, 2, 3, 1})
            .to(torch::kCPU);
    for (int64_t i = 0; i < count; ++i) {
      cv::Mat image(height, width, CV_32FC(dim));
      torch::from_blob(image.ptr<float>(), {height, width, dim}, torch::kFloat).copy_(output[i]);
      descriptors.push_back(std::move(image));
    }
  } catch (const c10::Error& e) {
    return absl::InternalError(absl::StrCat("descriptor network failed on ",
                                            count == 1 ? "a " : absl::StrCat(count, " "), width,
                                            "x", height, count == 1 ? " image: " : " images: ",
                                            e.what_without_backtrace()));
  }
  return descriptors;
}

}  // namespace don::model
