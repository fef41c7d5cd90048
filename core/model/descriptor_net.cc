#include "core/model/descriptor_net.h"

#include <ATen/autocast_mode.h>

#include <fstream>
#include <iterator>
#include <set>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"

namespace don::model {
namespace {

namespace F = torch::nn::functional;

constexpr char kFormatName[] = "don.descriptor_net";
constexpr int64_t kFormatVersion = 1;

torch::nn::Conv2d Conv3x3(int64_t in_planes, int64_t planes, int64_t stride, int64_t dilation) {
  return torch::nn::Conv2d(torch::nn::Conv2dOptions(in_planes, planes, 3)
                               .stride(stride)
                               .padding(dilation)
                               .dilation(dilation)
                               .bias(false));
}

// CPU (or CUDA) autocast to bfloat16 for the scope, like Python's torch.autocast: convolutions
// and matrix products take bfloat16 copies of their float32 inputs and weights (cached for the
// scope; the cache is cleared when the outermost scope ends, so each step re-casts the updated
// weights). Autograd records the casts, so gradients reach the float32 master weights.
class AutocastBf16Scope {
 public:
  explicit AutocastBf16Scope(bool cuda)
      : cuda_(cuda),
        was_enabled_(cuda ? at::autocast::is_enabled() : at::autocast::is_cpu_enabled()),
        previous_dtype_(cuda ? at::autocast::get_autocast_gpu_dtype()
                             : at::autocast::get_autocast_cpu_dtype()) {
    if (cuda_) {
      at::autocast::set_autocast_gpu_dtype(at::kBFloat16);
      at::autocast::set_enabled(true);
    } else {
      at::autocast::set_autocast_cpu_dtype(at::kBFloat16);
      at::autocast::set_cpu_enabled(true);
    }
    at::autocast::increment_nesting();
  }
  ~AutocastBf16Scope() {
    if (at::autocast::decrement_nesting() == 0) at::autocast::clear_cache();
    if (cuda_) {
      at::autocast::set_enabled(was_enabled_);
      at::autocast::set_autocast_gpu_dtype(previous_dtype_);
    } else {
      at::autocast::set_cpu_enabled(was_enabled_);
      at::autocast::set_autocast_cpu_dtype(previous_dtype_);
    }
  }
  AutocastBf16Scope(const AutocastBf16Scope&) = delete;
  AutocastBf16Scope& operator=(const AutocastBf16Scope&) = delete;

 private:
  const bool cuda_;
  const bool was_enabled_;
  const at::ScalarType previous_dtype_;
};

std::string ShapeString(const torch::Tensor& t) {
  return absl::StrCat("[", absl::StrJoin(t.sizes().vec(), ", "), "]");
}

// Reads a required entry of the top-level weight-file dict.
absl::StatusOr<torch::IValue> Field(const c10::impl::GenericDict& dict, const std::string& key,
                                    const std::string& path) {
  const torch::IValue k(key);
  if (!dict.contains(k)) {
    return absl::InvalidArgumentError(
        absl::StrCat("weight file ", path, " has no \"", key, "\" entry"));
  }
  return dict.at(k);
}

absl::StatusOr<std::array<float, 3>> FloatTriple(const torch::IValue& value,
                                                 const std::string& key) {
  if (!value.isList() || value.toListRef().size() != 3) {
    return absl::InvalidArgumentError(absl::StrCat("\"", key, "\" is not a list of 3 numbers"));
  }
  std::array<float, 3> out{};
  for (int i = 0; i < 3; ++i) {
    const torch::IValue& e = value.toListRef()[i];
    if (!e.isDouble() && !e.isInt()) {
      return absl::InvalidArgumentError(absl::StrCat("\"", key, "\"[", i, "] is not a number"));
    }
    out[i] = static_cast<float>(e.isDouble() ? e.toDouble() : e.toInt());
  }
  return out;
}

absl::StatusOr<ModelConfig> ConfigFromDict(const c10::impl::GenericDict& dict,
                                           const std::string& path) {
  ModelConfig config;
  auto format = Field(dict, "format", path);
  if (!format.ok()) return format.status();
  if (!format->isString() || format->toStringRef() != kFormatName) {
    return absl::InvalidArgumentError(absl::StrCat(
        "weight file ", path, " has format ", format->tagKind(), " ",
        format->isString() ? format->toStringRef() : "", ", expected \"", kFormatName, "\""));
  }
  auto version = Field(dict, "version", path);
  if (!version.ok()) return version.status();
  if (!version->isInt() || version->toInt() != kFormatVersion) {
    return absl::InvalidArgumentError(absl::StrCat("weight file ", path, " has version ",
                                                   version->isInt() ? version->toInt() : -1,
                                                   ", this build reads version ", kFormatVersion));
  }
  auto backbone = Field(dict, "backbone", path);
  if (!backbone.ok()) return backbone.status();
  if (!backbone->isString()) return absl::InvalidArgumentError("\"backbone\" is not a string");
  auto parsed_backbone = ParseBackbone(backbone->toStringRef());
  if (!parsed_backbone.ok()) return parsed_backbone.status();
  config.backbone = *parsed_backbone;

  auto dilation = Field(dict, "dilation", path);
  if (!dilation.ok()) return dilation.status();
  if (!dilation->isString()) return absl::InvalidArgumentError("\"dilation\" is not a string");
  auto parsed_dilation = ParseDilationScheme(dilation->toStringRef());
  if (!parsed_dilation.ok()) return parsed_dilation.status();
  config.dilation = *parsed_dilation;

  // Files written before the decoder option existed are the paper's dilated network.
  if (dict.contains(torch::IValue(std::string("decoder")))) {
    const torch::IValue decoder = dict.at(torch::IValue(std::string("decoder")));
    if (!decoder.isString()) return absl::InvalidArgumentError("\"decoder\" is not a string");
    auto parsed_decoder = ParseDecoder(decoder.toStringRef());
    if (!parsed_decoder.ok()) return parsed_decoder.status();
    config.decoder = *parsed_decoder;
    auto channels = Field(dict, "fpn_channels", path);
    if (!channels.ok()) return channels.status();
    if (!channels->isInt()) return absl::InvalidArgumentError("\"fpn_channels\" is not an int");
    config.fpn_channels = static_cast<int>(channels->toInt());
  }
  // Files written before the upsampling option existed use align_corners (kCorners).
  if (dict.contains(torch::IValue(std::string("upsampling")))) {
    const torch::IValue upsampling = dict.at(torch::IValue(std::string("upsampling")));
    if (!upsampling.isString()) {
      return absl::InvalidArgumentError("\"upsampling\" is not a string");
    }
    auto parsed_upsampling = ParseUpsampling(upsampling.toStringRef());
    if (!parsed_upsampling.ok()) return parsed_upsampling.status();
    config.upsampling = *parsed_upsampling;
  }
  auto dim = Field(dict, "descriptor_dim", path);
  if (!dim.ok()) return dim.status();
  if (!dim->isInt()) return absl::InvalidArgumentError("\"descriptor_dim\" is not an int");
  config.descriptor_dim = static_cast<int>(dim->toInt());

  auto normalize = Field(dict, "normalize_descriptors", path);
  if (!normalize.ok()) return normalize.status();
  if (!normalize->isBool()) {
    return absl::InvalidArgumentError("\"normalize_descriptors\" is not a bool");
  }
  config.normalize_descriptors = normalize->toBool();

  auto mean = Field(dict, "image_mean", path);
  if (!mean.ok()) return mean.status();
  auto mean_values = FloatTriple(*mean, "image_mean");
  if (!mean_values.ok()) return mean_values.status();
  config.image_mean = *mean_values;
  auto stddev = Field(dict, "image_std", path);
  if (!stddev.ok()) return stddev.status();
  auto std_values = FloatTriple(*stddev, "image_std");
  if (!std_values.ok()) return std_values.status();
  config.image_std = *std_values;

  absl::Status valid = ValidateModelConfig(config);
  if (!valid.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("weight file ", path, ": ", valid.message()));
  }
  return config;
}

}  // namespace

BasicBlockImpl::BasicBlockImpl(int64_t in_planes, int64_t planes, int64_t stride, int64_t dilation,
                               bool with_downsample) {
  conv1_ = register_module("conv1", Conv3x3(in_planes, planes, stride, dilation));
  bn1_ = register_module("bn1", torch::nn::BatchNorm2d(planes));
  conv2_ = register_module("conv2", Conv3x3(planes, planes, 1, dilation));
  bn2_ = register_module("bn2", torch::nn::BatchNorm2d(planes));
  if (with_downsample) {
    downsample_ = register_module(
        "downsample",
        torch::nn::Sequential(
            torch::nn::Conv2d(
                torch::nn::Conv2dOptions(in_planes, planes, 1).stride(stride).bias(false)),
            torch::nn::BatchNorm2d(planes)));
  }
}

torch::Tensor BasicBlockImpl::forward(torch::Tensor x) {
  torch::Tensor identity = downsample_ ? downsample_->forward(x) : x;
  torch::Tensor out = torch::relu(bn1_->forward(conv1_->forward(x)));
  out = bn2_->forward(conv2_->forward(out));
  out += identity;
  return torch::relu(out);
}

DescriptorNetImpl::DescriptorNetImpl(const ModelConfig& config) : config_(config) {
  const std::vector<int> blocks = config.backbone == Backbone::kResNet18
                                      ? std::vector<int>{2, 2, 2, 2}
                                      : std::vector<int>{3, 4, 6, 3};
  const bool torchvision = config.dilation == DilationScheme::kTorchvision;
  conv1_ = register_module(
      "conv1",
      torch::nn::Conv2d(torch::nn::Conv2dOptions(3, 64, 7).stride(2).padding(3).bias(false)));
  bn1_ = register_module("bn1", torch::nn::BatchNorm2d(64));
  layer1_ = register_module("layer1", MakeLayer(64, 64, blocks[0], 1, 1, 1));
  layer2_ = register_module("layer2", MakeLayer(64, 128, blocks[1], 2, 1, 1));
  if (config.decoder == Decoder::kFpn) {
    // Plain ResNet strides (32 at layer4) and a feature-pyramid decoder back to stride 4.
    layer3_ = register_module("layer3", MakeLayer(128, 256, blocks[2], 2, 1, 1));
    layer4_ = register_module("layer4", MakeLayer(256, 512, blocks[3], 2, 1, 1));
    const int64_t c = config.fpn_channels;
    auto lateral = [&](const char* name, int64_t in) {
      return register_module(name, torch::nn::Conv2d(torch::nn::Conv2dOptions(in, c, 1)));
    };
    lateral1_ = lateral("lateral1", 64);
    lateral2_ = lateral("lateral2", 128);
    lateral3_ = lateral("lateral3", 256);
    lateral4_ = lateral("lateral4", 512);
    smooth_ = register_module(
        "smooth", torch::nn::Conv2d(torch::nn::Conv2dOptions(c, c, 3).padding(1).bias(false)));
    smooth_bn_ = register_module("smooth_bn", torch::nn::BatchNorm2d(c));
    head_ = register_module(
        "head", torch::nn::Conv2d(torch::nn::Conv2dOptions(c, config.descriptor_dim, 1)));
  } else {
    // Output stride 8: layer3 and layer4 keep stride 1 and dilate instead.
    layer3_ =
        register_module("layer3", MakeLayer(128, 256, blocks[2], 1, 2, torchvision ? 1 : 2));
    layer4_ =
        register_module("layer4", MakeLayer(256, 512, blocks[3], 1, 4, torchvision ? 2 : 4));
    head_ = register_module(
        "head", torch::nn::Conv2d(torch::nn::Conv2dOptions(512, config.descriptor_dim, 1)));
  }

  torch::NoGradGuard no_grad;
  for (auto& module : modules(/*include_self=*/false)) {
    if (auto* conv = module->as<torch::nn::Conv2d>()) {
      torch::nn::init::kaiming_normal_(conv->weight, 0.0, torch::kFanOut, torch::kReLU);
    } else if (auto* bn = module->as<torch::nn::BatchNorm2d>()) {
      torch::nn::init::ones_(bn->weight);
      torch::nn::init::zeros_(bn->bias);
    }
  }
  torch::nn::init::normal_(head_->weight, 0.0, 0.01);
  torch::nn::init::zeros_(head_->bias);

  mean_ = torch::tensor(std::vector<float>(config.image_mean.begin(), config.image_mean.end()))
              .view({1, 3, 1, 1});
  std_ = torch::tensor(std::vector<float>(config.image_std.begin(), config.image_std.end()))
             .view({1, 3, 1, 1});
  SetPrecision(config.precision);
}

void DescriptorNetImpl::SetPrecision(Precision precision) {
  config_.precision = EffectivePrecision(precision, config_.device);
  bf16_ = config_.precision == Precision::kBf16;
  // Channels-last in both precisions: oneDNN's convolutions then run without reordering
  // activations (measured in docs/results.md, "Training step time against PyTorch; bf16 and
  // channels-last" (issue 28): fp32 NCHW -> channels-last ~1.4x on the cpu-default training
  // step; the image batch from NormalizeImages is already NHWC in memory).
  torch::NoGradGuard no_grad;
  for (torch::Tensor& parameter : parameters(/*recurse=*/true)) {
    if (parameter.dim() == 4 && !parameter.is_contiguous(at::MemoryFormat::ChannelsLast)) {
      parameter.set_data(parameter.data().contiguous(at::MemoryFormat::ChannelsLast));
    }
  }
}

torch::nn::Sequential DescriptorNetImpl::MakeLayer(int64_t in_planes, int64_t planes, int blocks,
                                                   int64_t stride, int64_t dilation,
                                                   int64_t first_block_dilation) {
  torch::nn::Sequential layer;
  const bool with_downsample = stride != 1 || in_planes != planes;
  layer->push_back(BasicBlock(in_planes, planes, stride, first_block_dilation, with_downsample));
  for (int i = 1; i < blocks; ++i) {
    layer->push_back(BasicBlock(planes, planes, 1, dilation, false));
  }
  return layer;
}

torch::Tensor DescriptorNetImpl::ForwardCoarse(torch::Tensor images) {
  torch::Tensor x = torch::relu(bn1_->forward(conv1_->forward(images)));
  x = torch::max_pool2d(x, /*kernel_size=*/3, /*stride=*/2, /*padding=*/1);
  if (config_.decoder == Decoder::kFpn) {
    const torch::Tensor c1 = layer1_->forward(x);
    const torch::Tensor c2 = layer2_->forward(c1);
    const torch::Tensor c3 = layer3_->forward(c2);
    const torch::Tensor c4 = layer4_->forward(c3);
    const bool aligned = config_.upsampling == Upsampling::kAligned;
    auto up_add = [aligned](const torch::Tensor& coarse, const torch::Tensor& fine) {
      if (aligned) return fine + UpsampleAligned(coarse, 2, fine.size(2), fine.size(3));
      return fine + F::interpolate(coarse, F::InterpolateFuncOptions()
                                               .size(std::vector<int64_t>{fine.size(2), fine.size(3)})
                                               .mode(torch::kBilinear)
                                               .align_corners(false));
    };
    torch::Tensor p = lateral4_->forward(c4);
    p = up_add(p, lateral3_->forward(c3));
    p = up_add(p, lateral2_->forward(c2));
    p = up_add(p, lateral1_->forward(c1));
    p = torch::relu(smooth_bn_->forward(smooth_->forward(p)));
    return head_->forward(p);
  }
  x = layer1_->forward(x);
  x = layer2_->forward(x);
  x = layer3_->forward(x);
  x = layer4_->forward(x);
  return head_->forward(x);
}

torch::Tensor DescriptorNetImpl::forward(torch::Tensor images) {
  const int64_t height = images.size(2);
  const int64_t width = images.size(3);
  const torch::Tensor input = images.contiguous(at::MemoryFormat::ChannelsLast);
  torch::Tensor coarse;
  if (bf16_) {
    AutocastBf16Scope autocast(images.is_cuda());
    coarse = ForwardCoarse(input);
  } else {
    coarse = ForwardCoarse(input);
  }
  torch::Tensor descriptors;
  if (config_.upsampling == Upsampling::kAligned) {
    const int64_t stride = config_.decoder == Decoder::kFpn ? 4 : 8;
    descriptors = UpsampleAligned(coarse.to(torch::kFloat), stride, height, width);
  } else {
    descriptors =
        F::interpolate(coarse.to(torch::kFloat), F::InterpolateFuncOptions()
                                                     .size(std::vector<int64_t>{height, width})
                                                     .mode(torch::kBilinear)
                                                     .align_corners(true));
  }
  if (config_.normalize_descriptors) {
    descriptors = F::normalize(descriptors, F::NormalizeFuncOptions().p(2).dim(1));
  }
  return descriptors;
}

torch::Tensor UpsampleAligned(const torch::Tensor& coarse, int64_t factor, int64_t height,
                              int64_t width) {
  const double f = static_cast<double>(factor);
  return F::interpolate(coarse, F::InterpolateFuncOptions()
                                    .scale_factor(std::vector<double>{f, f})
                                    .mode(torch::kBilinear)
                                    .align_corners(false)
                                    .recompute_scale_factor(false))
      .narrow(2, 0, height)
      .narrow(3, 0, width);
}

torch::Tensor DescriptorNetImpl::NormalizeImages(const torch::Tensor& rgb) const {
  return rgb.permute({0, 3, 1, 2})
      .to(torch::kFloat)
      .div(255.0f)
      .sub(mean_.to(rgb.device()))
      .div(std_.to(rgb.device()));
}

absl::StatusOr<torch::Device> ResolveDevice(const std::string& name) {
  if (absl::Status valid = ValidateDeviceName(name); !valid.ok()) return valid;
  if (name == "cpu") return torch::Device(torch::kCPU);
  if (!torch::cuda::is_available()) {
    return absl::FailedPreconditionError(absl::StrCat(
        "device '", name, "': this LibTorch has no CUDA support or sees no GPU "
        "(torch::cuda::is_available() is false); build against a CUDA LibTorch "
        "(README, GPU builds) or use the cpu device"));
  }
  const int index = name == "cuda" ? 0 : std::stoi(name.substr(5));
  const int count = static_cast<int>(torch::cuda::device_count());
  if (index >= count) {
    return absl::FailedPreconditionError(
        absl::StrCat("device '", name, "': only ", count, " GPU(s) visible"));
  }
  return torch::Device(torch::kCUDA, static_cast<c10::DeviceIndex>(index));
}

absl::Status SaveDescriptorNet(DescriptorNet& net, const std::string& path) {
  try {
    const ModelConfig& config = net->config();
    c10::Dict<std::string, torch::Tensor> state;
    torch::NoGradGuard no_grad;
    for (const auto& item : net->named_parameters(/*recurse=*/true)) {
      state.insert(item.key(), item.value().detach().to(torch::kCPU).clone().contiguous());
    }
    for (const auto& item : net->named_buffers(/*recurse=*/true)) {
      state.insert(item.key(), item.value().detach().to(torch::kCPU).clone().contiguous());
    }
    c10::impl::GenericDict dict(c10::StringType::get(), c10::AnyType::get());
    dict.insert(std::string("format"), std::string(kFormatName));
    dict.insert(std::string("version"), kFormatVersion);
    dict.insert(std::string("backbone"), BackboneName(config.backbone));
    dict.insert(std::string("dilation"), DilationSchemeName(config.dilation));
    dict.insert(std::string("decoder"), DecoderName(config.decoder));
    dict.insert(std::string("fpn_channels"), static_cast<int64_t>(config.fpn_channels));
    dict.insert(std::string("upsampling"), UpsamplingName(config.upsampling));
    dict.insert(std::string("descriptor_dim"), static_cast<int64_t>(config.descriptor_dim));
    dict.insert(std::string("normalize_descriptors"), config.normalize_descriptors);
    dict.insert(
        std::string("image_mean"),
        c10::List<double>(std::vector<double>(config.image_mean.begin(), config.image_mean.end())));
    dict.insert(std::string("image_std"), c10::List<double>(std::vector<double>(
                                              config.image_std.begin(), config.image_std.end())));
    dict.insert(std::string("state_dict"), state);
    const std::vector<char> bytes = torch::pickle_save(torch::IValue(dict));
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
    out.close();
    if (!out) return absl::InternalError(absl::StrCat("cannot write weight file ", path));
    return absl::OkStatus();
  } catch (const c10::Error& e) {
    return absl::InternalError(
        absl::StrCat("saving weight file ", path, " failed: ", e.what_without_backtrace()));
  }
}

absl::StatusOr<DescriptorNet> LoadDescriptorNet(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat("cannot open weight file ", path));
  const std::vector<char> bytes((std::istreambuf_iterator<char>(in)),
                                std::istreambuf_iterator<char>());
  try {
    const torch::IValue value = torch::pickle_load(bytes);
    if (!value.isGenericDict()) {
      return absl::InvalidArgumentError(
          absl::StrCat("weight file ", path, " holds a ", value.tagKind(), ", not a dict"));
    }
    const c10::impl::GenericDict dict = value.toGenericDict();
    auto config = ConfigFromDict(dict, path);
    if (!config.ok()) return config.status();
    auto state_value = Field(dict, "state_dict", path);
    if (!state_value.ok()) return state_value.status();
    if (!state_value->isGenericDict()) {
      return absl::InvalidArgumentError(
          absl::StrCat("weight file ", path, ": \"state_dict\" is not a dict"));
    }
    const c10::impl::GenericDict state = state_value->toGenericDict();

    DescriptorNet net(*config);
    torch::NoGradGuard no_grad;
    std::set<std::string> expected;
    auto copy_into = [&](const std::string& name, torch::Tensor& target) -> absl::Status {
      expected.insert(name);
      const torch::IValue key(name);
      if (!state.contains(key)) {
        return absl::InvalidArgumentError(
            absl::StrCat("weight file ", path, " lacks tensor \"", name, "\""));
      }
      const torch::IValue& entry = state.at(key);
      if (!entry.isTensor()) {
        return absl::InvalidArgumentError(
            absl::StrCat("weight file ", path, ": \"", name, "\" is not a tensor"));
      }
      const torch::Tensor source = entry.toTensor();
      if (source.sizes() != target.sizes()) {
        return absl::InvalidArgumentError(absl::StrCat(
            "weight file ", path, ": \"", name, "\" has shape ", ShapeString(source), ", the ",
            BackboneName(config->backbone), " network expects ", ShapeString(target)));
      }
      target.copy_(source.to(target.dtype()));
      return absl::OkStatus();
    };
    for (auto& item : net->named_parameters(/*recurse=*/true)) {
      absl::Status status = copy_into(item.key(), item.value());
      if (!status.ok()) return status;
    }
    for (auto& item : net->named_buffers(/*recurse=*/true)) {
      absl::Status status = copy_into(item.key(), item.value());
      if (!status.ok()) return status;
    }
    std::vector<std::string> unexpected;
    for (const auto& entry : state) {
      const std::string name = entry.key().isString() ? entry.key().toStringRef() : "?";
      if (expected.count(name) == 0) unexpected.push_back(name);
    }
    if (!unexpected.empty()) {
      return absl::InvalidArgumentError(
          absl::StrCat("weight file ", path, " has tensors the ", BackboneName(config->backbone),
                       " network does not: ", absl::StrJoin(unexpected, ", ")));
    }
    return net;
  } catch (const c10::Error& e) {
    return absl::InvalidArgumentError(
        absl::StrCat("cannot read weight file ", path, ": ", e.what_without_backtrace()));
  }
}

}  // namespace don::model
