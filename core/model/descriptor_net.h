#pragma once
// The descriptor network as a LibTorch module, plus its weight file.
//
// Internal header: it includes <torch/torch.h> (~26 s per translation unit), so only the few .cc
// files that run or train the network include it (core/model, core/training, the step bench).
// Everything else uses core/model/descriptor_model.h, which exposes plain OpenCV/std types.
//
// Parameter names are stable and equal torchvision's ResNet names, so weight files load:
//   conv1.weight, bn1.{weight,bias,running_mean,running_var,num_batches_tracked},
//   layer{1..4}.{i}.conv{1,2}.weight, layer{1..4}.{i}.bn{1,2}.*, layer{2..4}.0.downsample.{0,1}.*,
//   head.weight (D x 512 x 1 x 1), head.bias (D).
// The math is documented in core/model/model_config.h.
//
// Weight file ("don.descriptor_net" format, version 1): a zip-format pickle of a dict, as written
// by Python's torch.save and by torch::pickle_save, read by torch::pickle_load and torch.load:
//   {"format": "don.descriptor_net", "version": 1, "backbone": "resnet18"|"resnet34",
//    "dilation": "every_block"|"torchvision", "decoder": "dilated8"|"fpn", "fpn_channels": int,
//    "upsampling": "corners"|"aligned" (absent: corners), "descriptor_dim": int,
//    "normalize_descriptors": bool, "image_mean": [3 floats], "image_std": [3 floats],
//    "state_dict": {name: tensor}}   (every parameter and buffer above, float32 / int64)
// scripts/import_weights.py writes it from torchvision or original-implementation checkpoints.

#include <torch/torch.h>

#include <string>
#include <utility>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/model/model_config.h"

namespace don::model {

/// ResNet basic block (two 3x3 convolutions + identity or 1x1 projection shortcut). `dilation`
/// applies to both 3x3 convolutions (padding = dilation keeps the size at stride 1).
class BasicBlockImpl : public torch::nn::Module {
 public:
  BasicBlockImpl(int64_t in_planes, int64_t planes, int64_t stride, int64_t dilation,
                 bool with_downsample);
  torch::Tensor forward(torch::Tensor x);

 private:
  torch::nn::Conv2d conv1_{nullptr}, conv2_{nullptr};
  torch::nn::BatchNorm2d bn1_{nullptr}, bn2_{nullptr};
  torch::nn::Sequential downsample_{nullptr};
};
TORCH_MODULE(BasicBlock);

/// ResNet-18/34 FCN with output stride 8 and a 1x1 head to D channels. Not thread-safe for
/// training; forward in eval mode under NoGradGuard may run from one thread at a time.
class DescriptorNetImpl : public torch::nn::Module {
 public:
  /// `config` must be valid (ValidateModelConfig). Initialises like torchvision (Kaiming normal
  /// fan_out convolutions, BatchNorm weight 1 / bias 0) and the head N(0, 0.01), bias 0, from
  /// Torch's global RNG.
  explicit DescriptorNetImpl(const ModelConfig& config);

  /// images: N x 3 x H x W float, already normalised (NormalizeImages). Returns N x D x H x W
  /// float32 whatever the precision (under kBf16 the trunk, decoder and head run in bfloat16
  /// autocast; the upsampling and unit-length scaling run in float32).
  torch::Tensor forward(torch::Tensor images);

  /// Switches the arithmetic (see model::Precision): EffectivePrecision(precision,
  /// config().device) becomes config().precision. Also converts every 4-D parameter to
  /// channels-last memory, which both precisions use (in place: the parameter objects, and an
  /// optimizer holding them, stay valid). Call before training starts or between steps, not
  /// during a forward pass. The constructor calls it with config.precision.
  void SetPrecision(Precision precision);

  /// The stride-8 head output before upsampling: N x D x ceil(H/8) x ceil(W/8) (for the
  /// usual sizes). forward() = Upsample(ForwardCoarse(x)) (+ unit-length scaling).
  torch::Tensor ForwardCoarse(torch::Tensor images);

  /// rgb: N x H x W x 3 uint8 (RGB order) -> N x 3 x H x W float, (rgb / 255 - mean) / std.
  torch::Tensor NormalizeImages(const torch::Tensor& rgb) const;

  const ModelConfig& config() const { return config_; }

 private:
  torch::nn::Sequential MakeLayer(int64_t in_planes, int64_t planes, int blocks, int64_t stride,
                                  int64_t dilation, int64_t first_block_dilation);

  ModelConfig config_;
  bool bf16_ = false;  // config_.precision == kBf16, cached for forward()
  torch::nn::Conv2d conv1_{nullptr};
  torch::nn::BatchNorm2d bn1_{nullptr};
  torch::nn::Sequential layer1_{nullptr}, layer2_{nullptr}, layer3_{nullptr}, layer4_{nullptr};
  torch::nn::Conv2d head_{nullptr};
  // Decoder::kFpn only: lateral 1x1 convs (layer1..layer4 -> fpn_channels) and the smoothing
  // 3x3 conv + BatchNorm at stride 4.
  torch::nn::Conv2d lateral1_{nullptr}, lateral2_{nullptr}, lateral3_{nullptr},
      lateral4_{nullptr}, smooth_{nullptr};
  torch::nn::BatchNorm2d smooth_bn_{nullptr};
  torch::Tensor mean_, std_;  // 1 x 3 x 1 x 1, not registered (not part of the state dict)
};
TORCH_MODULE(DescriptorNet);

/// Upsampling::kAligned's resampling: `coarse` (N x C x h x w, cell k centred on fine pixel
/// factor * k) to N x C x height x width, bilinear at exactly `factor` with half-pixel centres
/// (fine pixel x reads coarse position (x + 0.5) / factor - 0.5, the same offset everywhere),
/// then cut to height x width. Needs factor * h >= height and factor * w >= width, as every
/// stride-`factor` map of a height x width input has.
torch::Tensor UpsampleAligned(const torch::Tensor& coarse, int64_t factor, int64_t height,
                              int64_t width);

/// The Torch device for a ModelConfig::device name. INVALID_ARGUMENT for a malformed name;
/// FAILED_PRECONDITION naming the device when this LibTorch has no CUDA support, no GPU is
/// visible, or the index is past the last GPU.
absl::StatusOr<torch::Device> ResolveDevice(const std::string& name);

/// Writes the network and its config in the weight-file format above, from CPU copies of the
/// tensors (the file loads on any device). Catches Torch errors.
absl::Status SaveDescriptorNet(DescriptorNet& net, const std::string& path);

/// Reads a weight file: builds the network from the stored config (num_threads and seed keep
/// their defaults) and copies every parameter and buffer. NOT_FOUND if the file is missing,
/// INVALID_ARGUMENT naming the key if a tensor is missing, extra, or of the wrong shape.
absl::StatusOr<DescriptorNet> LoadDescriptorNet(const std::string& path);

}  // namespace don::model
