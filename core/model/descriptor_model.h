#pragma once
// Dense descriptor inference: an RGB image in, a D-channel descriptor image out.
//
// The network and its normalisation are described in core/model/model_config.h. Images are
// OpenCV matrices in RGB channel order (not OpenCV's usual BGR): convert with
// cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB) after cv::imread. Pixel (u, v) is column u, row v.
// The descriptor image is CV_32FC(D), H x W, channel d = descriptor component d (HWC layout);
// read one descriptor with core/model/best_match.h's DescriptorAt.
//
// This header has no Torch types (the network lives behind a pimpl in descriptor_model.cc).
// Thread safety: Compute is not safe to call from several threads on one DescriptorModel; use one
// model per thread. The LibTorch thread count is process-wide (ModelConfig::num_threads).

#include <memory>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/model/model_config.h"

namespace don::model {

/// OK when networks can run on `device` (ModelConfig::device) in this build; INVALID_ARGUMENT for
/// a malformed name, FAILED_PRECONDITION naming it when it is not there (e.g. "cuda" with a
/// CPU-only LibTorch).
absl::Status CheckDeviceAvailable(const std::string& device);

/// OK for an image Compute takes (non-empty, 2-D, CV_8UC3); otherwise INVALID_ARGUMENT naming
/// its channels and depth.
absl::Status CheckRgbImage(const cv::Mat& rgb);

class DescriptorModel {
 public:
  /// A randomly initialised network (torchvision-style init, head N(0, 0.01)) seeded with
  /// config.seed, on config.device. INVALID_ARGUMENT for a bad config, FAILED_PRECONDITION for a
  /// device that is not there.
  static absl::StatusOr<std::unique_ptr<DescriptorModel>> Create(const ModelConfig& config);

  /// A network from a weight file (core/model/descriptor_net.h documents the format; write one
  /// from torchvision or original-implementation weights with scripts/import_weights.py).
  /// `num_threads`, `device` and `precision` as in ModelConfig (FAILED_PRECONDITION for a
  /// device that is not there; bf16 on a CPU without bf16 support runs in fp32, see
  /// EffectivePrecision). The default precision is ModelConfig's.
  static absl::StatusOr<std::unique_ptr<DescriptorModel>> Load(
      const std::string& path, int num_threads = 0, const std::string& device = "cpu",
      Precision precision = ModelConfig().precision);

  ~DescriptorModel();
  DescriptorModel(const DescriptorModel&) = delete;
  DescriptorModel& operator=(const DescriptorModel&) = delete;

  /// Writes the weights and config to `path` (readable by Load and by Python's torch.load).
  absl::Status Save(const std::string& path) const;

  /// The descriptor image of `rgb` (CV_8UC3, RGB order, non-empty): CV_32FC(D), same size.
  /// Runs in eval mode (BatchNorm running statistics) without autograd, in config().precision
  /// (the descriptors are float32 either way).
  /// INVALID_ARGUMENT for an empty image or another type than CV_8UC3.
  absl::StatusOr<cv::Mat> Compute(const cv::Mat& rgb) const;

  /// The descriptor images of several images of one size, in one forward pass (a batch of
  /// N): element i describes rgbs[i]. Each result equals Compute's of that image up to float
  /// rounding (eval-mode BatchNorm makes every image independent of the others).
  /// INVALID_ARGUMENT for an empty list, an image Compute would refuse (CheckRgbImage) or
  /// images of different sizes.
  absl::StatusOr<std::vector<cv::Mat>> ComputeBatch(const std::vector<cv::Mat>& rgbs) const;

  const ModelConfig& config() const;
  int descriptor_dim() const { return config().descriptor_dim; }

 private:
  struct Impl;
  explicit DescriptorModel(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace don::model
