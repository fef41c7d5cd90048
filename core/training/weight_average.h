#pragma once
// Weight averaging over the end of a training run (stochastic weight averaging, Izmailov et al.
// 2018): the model written is the uniform mean of the network's weights at evenly spaced steps
// in the run's last part, instead of the last step's weights. With two pairs a step the last
// iterates scatter around the minimum they were heading for; their mean lies nearer it.
//
// The mean covers every parameter and every floating-point buffer (BatchNorm's running means
// and variances); integer buffers (BatchNorm's step counts) take the last step's values. The
// running sum is kept in float64 and saved with each checkpoint, so a resumed run averages
// exactly what an uninterrupted one does.
//
// Not thread-safe; one per training run.

#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "core/model/descriptor_net.h"

namespace don::training {

/// Which steps are averaged: every `every`-th step in the last `last_fraction` of a run of
/// `total_steps` (steps s with total_steps - floor(total_steps * last_fraction) < s <=
/// total_steps and s % every == 0). last_fraction 0: none (averaging off).
bool IsAveragedStep(int step, int total_steps, double last_fraction, int every);

class WeightAverage {
 public:
  /// Adds the network's current weights to the sum.
  void Add(model::DescriptorNet& net);
  /// Writes the mean into the network's parameters and floating-point buffers (in place). An
  /// error when nothing was added or the network's tensors differ from those added.
  absl::Status ApplyTo(model::DescriptorNet& net) const;

  int count() const { return count_; }

  /// The running sum and count, for checkpoints, with the run length its steps were chosen for
  /// (a file that holds no sum when count is 0).
  absl::Status Save(const std::string& path, int total_steps) const;
  /// Replaces this average by the one saved at `path` when it was saved for a run of
  /// `total_steps`; otherwise (a run resumed to another length: its averaged steps are others)
  /// starts empty.
  absl::Status Load(const std::string& path, int total_steps);

 private:
  std::vector<torch::Tensor> sums_;  // float64, in named_parameters then named_buffers order
  int count_ = 0;
};

}  // namespace don::training
