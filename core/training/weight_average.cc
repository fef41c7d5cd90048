#include "core/training/weight_average.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"

namespace don::training {
namespace {

// Parameters, then buffers, in the module's registration order (the same order every time).
std::vector<torch::Tensor> NetworkTensors(model::DescriptorNet& net) {
  std::vector<torch::Tensor> tensors;
  for (const auto& item : net->named_parameters(/*recurse=*/true)) tensors.push_back(item.value());
  for (const auto& item : net->named_buffers(/*recurse=*/true)) tensors.push_back(item.value());
  return tensors;
}

}  // namespace

bool IsAveragedStep(int step, int total_steps, double last_fraction, int every) {
  if (!(last_fraction > 0) || every <= 0) return false;
  const int last_steps = static_cast<int>(std::floor(total_steps * std::min(1.0, last_fraction)));
  return step > total_steps - last_steps && step <= total_steps && step % every == 0;
}

void WeightAverage::Add(model::DescriptorNet& net) {
  torch::NoGradGuard no_grad;
  const std::vector<torch::Tensor> tensors = NetworkTensors(net);
  if (count_ == 0) {
    sums_.clear();
    for (const torch::Tensor& t : tensors) {
      sums_.push_back(t.is_floating_point() ? t.detach().to(torch::kCPU, torch::kFloat64).clone()
                                            : torch::Tensor());
    }
  } else {
    for (size_t i = 0; i < tensors.size() && i < sums_.size(); ++i) {
      if (sums_[i].defined()) sums_[i].add_(tensors[i].detach().to(torch::kCPU, torch::kFloat64));
    }
  }
  ++count_;
}

absl::Status WeightAverage::ApplyTo(model::DescriptorNet& net) const {
  if (count_ == 0) return absl::FailedPreconditionError("no weights were added to the average");
  torch::NoGradGuard no_grad;
  const std::vector<torch::Tensor> tensors = NetworkTensors(net);
  if (tensors.size() != sums_.size()) {
    return absl::FailedPreconditionError(
        absl::StrCat("the average holds ", sums_.size(), " tensors, the network ", tensors.size()));
  }
  for (size_t i = 0; i < tensors.size(); ++i) {
    if (!sums_[i].defined()) continue;
    if (sums_[i].sizes() != tensors[i].sizes()) {
      return absl::FailedPreconditionError(
          absl::StrCat("tensor ", i, " of the average has another shape than the network's"));
    }
  }
  for (size_t i = 0; i < tensors.size(); ++i) {
    if (!sums_[i].defined()) continue;
    torch::Tensor target = tensors[i];
    target.copy_((sums_[i] / static_cast<double>(count_)).to(target.device(), target.dtype()));
  }
  return absl::OkStatus();
}

absl::Status WeightAverage::Save(const std::string& path, int total_steps) const {
  try {
    std::vector<torch::Tensor> saved;
    saved.push_back(
        torch::tensor({static_cast<int64_t>(count_), static_cast<int64_t>(total_steps)}));
    for (const torch::Tensor& s : sums_) {
      // An undefined sum (an integer buffer) is saved as an empty marker.
      saved.push_back(s.defined() ? s : torch::empty({0}, torch::kInt64));
    }
    torch::save(saved, path);
  } catch (const c10::Error& e) {
    return absl::InternalError(
        absl::StrCat("cannot save the weight average to ", path, ": ", e.what_without_backtrace()));
  }
  return absl::OkStatus();
}

absl::Status WeightAverage::Load(const std::string& path, int total_steps) {
  std::vector<torch::Tensor> saved;
  try {
    torch::load(saved, path);
  } catch (const c10::Error& e) {
    return absl::DataLossError(
        absl::StrCat("cannot read the weight average ", path, ": ", e.what_without_backtrace()));
  }
  if (saved.empty() || saved[0].numel() != 2 || saved[0].scalar_type() != torch::kInt64) {
    return absl::DataLossError(absl::StrCat("weight average ", path, " has no count"));
  }
  count_ = 0;
  sums_.clear();
  if (saved[0][1].item<int64_t>() != total_steps) return absl::OkStatus();
  count_ = static_cast<int>(saved[0][0].item<int64_t>());
  for (size_t i = 1; i < saved.size(); ++i) {
    sums_.push_back(saved[i].scalar_type() == torch::kFloat64 ? saved[i] : torch::Tensor());
  }
  return absl::OkStatus();
}

}  // namespace don::training
