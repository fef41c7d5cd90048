#pragma once
// Configuration of the dense descriptor network (Florence, Manuelli, Tedrake, CoRL 2018, Sec. 3
// and the appendix; the reference implementation's "ResNet34-8s" FCN).
//
// The network maps an RGB image I (H x W, 8-bit) to a descriptor image f(I) (D x H x W, float):
//   x = (I / 255 - mean) / std                      per RGB channel (image_mean / image_std)
//   y = ResNet-18/34 trunk with output stride 8      layer3 dilation 2, layer4 dilation 4
//   z = 1x1 conv 512 -> D                            the "head", init N(0, 0.01), bias 0
//   f = bilinear upsampling of z to H x W            align_corners = true
//   f = f / |f|_2 per pixel                          only if normalize_descriptors
// Plain value type; no Torch types. Thread-safe as a value.

#include <array>
#include <cstdint>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace don::model {

/// The ResNet trunk. ResNet-34 is the paper's; ResNet-18 is about twice as fast.
enum class Backbone { kResNet18, kResNet34 };

/// Where the dilation starts inside the dilated layers (layer3: 2, layer4: 4).
enum class DilationScheme {
  /// Every block of layer3 uses dilation 2 and every block of layer4 dilation 4, the first
  /// block's 3x3 convolutions included. This is the original pytorch-dense-correspondence
  /// ResNet34-8s (pytorch-segmentation-detection's dilated ResNet) and the default.
  kEveryBlock,
  /// torchvision's `replace_stride_with_dilation` semantics: the first block of a dilated layer
  /// keeps the previous layer's dilation (1 for layer3, 2 for layer4), the rest use the new one.
  kTorchvision,
};

/// "resnet18" / "resnet34"; "every_block" / "torchvision" (the names used in weight files).
/// How descriptors get back to full resolution.
/// - kDilated8 (the paper): layer3/layer4 dilated instead of strided (output stride 8), a 1x1
///   head, bilinear upsampling. Expensive: layer4 runs at 1/8 resolution.
/// - kFpn: a plain stride-32 ResNet with a feature-pyramid decoder (lateral 1x1 convs from
///   layer1..layer4, top-down upsample-and-add to stride 4, a 3x3 conv), then the 1x1 head and
///   bilinear upsampling. About 4x cheaper for ResNet-18 at 320x240, with skip connections for
///   pixel precision (DESIGN.md, "levers").
enum class Decoder { kDilated8, kFpn };
std::string DecoderName(Decoder decoder);
absl::StatusOr<Decoder> ParseDecoder(const std::string& name);

/// How the decoder's coarse maps are resampled to finer ones and, at the end, to the input's
/// pixels. Cell k of a stride-s map is centred on input pixel s * k.
/// - kCorners (the paper's network; every model file without the field): bilinear with
///   align_corners, to the finer map's size. The last map's corner cells land on the image's
///   corner pixels, so pixel x reads the cell of input pixel x * s (w - 1) / (W - 1): up to s - 1
///   pixels from x across the image, by an amount that depends on the image size. A crop at a
///   random place, or a whole image of another size, sees its features shifted differently.
/// - kAligned: bilinear at exactly the stride's factor (half-pixel centres, then cut to the
///   finer size): every pixel reads its features at the same offset from itself, at every place
///   and image size, so a match's two pixels are compared at the same place on the object.
enum class Upsampling { kCorners, kAligned };
std::string UpsamplingName(Upsampling upsampling);  ///< "corners" / "aligned"
absl::StatusOr<Upsampling> ParseUpsampling(const std::string& name);

/// Arithmetic of the network's convolutions and matrix products (a runtime choice, like the
/// device; weight files always hold float32).
/// - kFp32: float32 everywhere.
/// - kBf16: mixed precision. Convolutions and matrix products run in bfloat16 (LibTorch CPU
///   autocast; oneDNN's AVX512_BF16 / AMX kernels), with channels-last weights and activations;
///   master weights, optimizer state, BatchNorm statistics, the loss and the returned descriptors
///   stay float32. Needs a CPU with avx512_bf16 or amx_bf16 (EffectivePrecision falls back to
///   kFp32 with a log line otherwise); on CUDA devices it is the same autocast on the GPU.
enum class Precision { kFp32, kBf16 };
std::string PrecisionName(Precision precision);  ///< "fp32" / "bf16"
absl::StatusOr<Precision> ParsePrecision(const std::string& name);

/// True when this CPU has native bfloat16 dot products (the avx512_bf16 or amx_bf16 flag in
/// /proc/cpuinfo). Read once and cached; thread-safe.
bool CpuSupportsBf16();

/// `requested`, or kFp32 when it is kBf16 on a "cpu" device whose CPU lacks bf16 support (then
/// it writes one line to stderr saying so, once per process).
Precision EffectivePrecision(Precision requested, const std::string& device);

std::string BackboneName(Backbone backbone);
absl::StatusOr<Backbone> ParseBackbone(const std::string& name);
std::string DilationSchemeName(DilationScheme scheme);
absl::StatusOr<DilationScheme> ParseDilationScheme(const std::string& name);

struct ModelConfig {
  Backbone backbone = Backbone::kResNet34;
  DilationScheme dilation = DilationScheme::kEveryBlock;
  /// Descriptor dimension D, 1..512 (the paper's default is 3).
  Decoder decoder = Decoder::kDilated8;
  int fpn_channels = 96;  ///< decoder width for kFpn
  Upsampling upsampling = Upsampling::kCorners;
  int descriptor_dim = 3;
  /// Scale every descriptor to unit length (off in the paper).
  bool normalize_descriptors = false;
  /// Per-channel RGB mean and std of the input normalisation (the paper's values).
  std::array<float, 3> image_mean = {0.5573f, 0.3742f, 0.3702f};
  std::array<float, 3> image_std = {0.2434f, 0.2987f, 0.3188f};
  /// Intra-op threads for LibTorch (process-wide setting); 0 = std::thread::hardware_concurrency.
  int num_threads = 0;
  /// Seed for the random initialisation in DescriptorModel::Create (seeds Torch's global RNG).
  uint64_t seed = 0;
  /// Where the network runs (a runtime choice, not stored in weight files): "cpu", "cuda" or
  /// "cuda:N". CUDA needs a CUDA build of LibTorch and a visible GPU (README, "GPU builds");
  /// weight files are written from CPU copies, so they load on any device.
  std::string device = "cpu";
  /// Arithmetic of the forward and backward pass (see Precision; a runtime choice, not stored
  /// in weight files). Default measured in docs/results.md, "Training step time against
  /// PyTorch; bf16 and channels-last" (issue 28): bf16 runs the cpu-default training step ~2x
  /// faster here.
  Precision precision = Precision::kBf16;
};

/// OK, or INVALID_ARGUMENT naming the bad field and value.
absl::Status ValidateModelConfig(const ModelConfig& config);

/// OK for "cpu", "cuda" and "cuda:N"; INVALID_ARGUMENT naming the value otherwise. (Whether the
/// device exists is checked where the network is built: model::ResolveDevice.)
absl::Status ValidateDeviceName(const std::string& device);

}  // namespace don::model
