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

absl::StatusOr<cv::Mat> DescriptorModel::Compute(const cv::Mat& rgb) const {
  if (rgb.empty()) return absl::InvalidArgumentError("image is empty");
  if (rgb.type() != CV_8UC3 || rgb.dims != 2) {
    return absl::InvalidArgumentError(
        absl::StrCat("image has ", rgb.channels(), " channels of OpenCV depth ", rgb.depth(),
                     " (type ", rgb.type(), "), expected 8-bit RGB CV_8UC3 (type ", CV_8UC3, ")"));
  }
  const cv::Mat input = rgb.isContinuous() ? rgb : rgb.clone();
  const int height = input.rows;
  const int width = input.cols;
  const int dim = impl_->config.descriptor_dim;
  cv::Mat descriptors(height, width, CV_32FC(dim));
  try {
    c10::InferenceMode inference;
    const torch::Tensor pixels = torch::from_blob(const_cast<uint8_t*>(input.ptr<uint8_t>()),
                                                  {1, height, width, 3}, torch::kUInt8)
                                     .to(impl_->device);
    const torch::Tensor output = impl_->net->forward(impl_->net->NormalizeImages(pixels));
    torch::from_blob(descriptors.ptr<float>(), {height, width, dim}, torch::kFloat)
        .copy_(output[0].permute({1, 2, 0}).to(torch::kCPU));
  } catch (const c10::Error& e) {
    return absl::InternalError(absl::StrCat("descriptor network failed on a ", width, "x", height,
                                            " image: ", e.what_without_backtrace()));
  }
  return descriptors;
}

}  // namespace don::model
