#include "core/model/model_config.h"

#include <cmath>
#include <cstdio>
#include <fstream>
#include <mutex>
#include <sstream>

#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"

namespace don::model {

std::string BackboneName(Backbone backbone) {
  switch (backbone) {
    case Backbone::kResNet18:
      return "resnet18";
    case Backbone::kResNet34:
      return "resnet34";
  }
  return "unknown";
}

absl::StatusOr<Backbone> ParseBackbone(const std::string& name) {
  if (name == "resnet18") return Backbone::kResNet18;
  if (name == "resnet34") return Backbone::kResNet34;
  return absl::InvalidArgumentError(
      absl::StrCat("unknown backbone \"", name, "\" (expected resnet18 or resnet34)"));
}

std::string DecoderName(Decoder decoder) {
  return decoder == Decoder::kFpn ? "fpn" : "dilated8";
}

absl::StatusOr<Decoder> ParseDecoder(const std::string& name) {
  if (name == "dilated8") return Decoder::kDilated8;
  if (name == "fpn") return Decoder::kFpn;
  return absl::InvalidArgumentError(
      absl::StrCat("unknown decoder \"", name, "\" (expected dilated8 or fpn)"));
}

std::string UpsamplingName(Upsampling upsampling) {
  return upsampling == Upsampling::kAligned ? "aligned" : "corners";
}

absl::StatusOr<Upsampling> ParseUpsampling(const std::string& name) {
  if (name == "corners") return Upsampling::kCorners;
  if (name == "aligned") return Upsampling::kAligned;
  return absl::InvalidArgumentError(
      absl::StrCat("unknown upsampling \"", name, "\" (expected corners or aligned)"));
}

std::string DilationSchemeName(DilationScheme scheme) {
  switch (scheme) {
    case DilationScheme::kEveryBlock:
      return "every_block";
    case DilationScheme::kTorchvision:
      return "torchvision";
  }
  return "unknown";
}

absl::StatusOr<DilationScheme> ParseDilationScheme(const std::string& name) {
  if (name == "every_block") return DilationScheme::kEveryBlock;
  if (name == "torchvision") return DilationScheme::kTorchvision;
  return absl::InvalidArgumentError(
      absl::StrCat("unknown dilation scheme \"", name, "\" (expected every_block or torchvision)"));
}

std::string PrecisionName(Precision precision) {
  return precision == Precision::kBf16 ? "bf16" : "fp32";
}

absl::StatusOr<Precision> ParsePrecision(const std::string& name) {
  if (name == "fp32") return Precision::kFp32;
  if (name == "bf16") return Precision::kBf16;
  return absl::InvalidArgumentError(
      absl::StrCat("unknown precision \"", name, "\" (expected fp32 or bf16)"));
}

bool CpuSupportsBf16() {
  static const bool supported = [] {
    std::ifstream cpuinfo("/proc/cpuinfo");
    std::string line;
    while (std::getline(cpuinfo, line)) {
      if (line.rfind("flags", 0) != 0) continue;
      std::istringstream words(line);
      std::string word;
      while (words >> word) {
        if (word == "avx512_bf16" || word == "amx_bf16") return true;
      }
      return false;  // the first processor's flags speak for all
    }
    return false;
  }();
  return supported;
}

Precision EffectivePrecision(Precision requested, const std::string& device) {
  if (requested != Precision::kBf16 || device != "cpu" || CpuSupportsBf16()) return requested;
  static std::once_flag logged;
  std::call_once(logged, [] {
    std::fprintf(stderr,
                 "precision bf16 requested, but this CPU has neither avx512_bf16 nor amx_bf16 "
                 "(/proc/cpuinfo): running in fp32\n");
  });
  return Precision::kFp32;
}

absl::Status ValidateDeviceName(const std::string& device) {
  int index = 0;
  if (device == "cpu" || device == "cuda" ||
      (absl::StartsWith(device, "cuda:") && absl::SimpleAtoi(device.substr(5), &index) &&
       index >= 0)) {
    return absl::OkStatus();
  }
  return absl::InvalidArgumentError(
      absl::StrCat("device '", device, "' is not one of cpu, cuda, cuda:N"));
}

absl::Status ValidateModelConfig(const ModelConfig& config) {
  if (config.descriptor_dim < 1 || config.descriptor_dim > 512) {
    return absl::InvalidArgumentError(
        absl::StrCat("descriptor_dim ", config.descriptor_dim, " outside [1, 512]"));
  }
  if (config.fpn_channels < 8 || config.fpn_channels > 1024) {
    return absl::InvalidArgumentError(
        absl::StrCat("fpn_channels ", config.fpn_channels, " outside [8, 1024]"));
  }
  if (config.num_threads < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("num_threads ", config.num_threads, " is negative"));
  }
  if (absl::Status device = ValidateDeviceName(config.device); !device.ok()) return device;
  for (int c = 0; c < 3; ++c) {
    if (!std::isfinite(config.image_mean[c])) {
      return absl::InvalidArgumentError(
          absl::StrCat("image_mean[", c, "] = ", config.image_mean[c], " is not finite"));
    }
    if (!(config.image_std[c] > 0) || !std::isfinite(config.image_std[c])) {
      return absl::InvalidArgumentError(
          absl::StrCat("image_std[", c, "] = ", config.image_std[c], " must be finite and > 0"));
    }
  }
  return absl::OkStatus();
}

}  // namespace don::model
