#pragma once
// Training presets: the paper's recipe (standard-SO, paper §5.1) and its ablations (Fig. 4:
// no-hard-neg, no-masking, Schmidt), the multi-object modes (consistent, specific,
// specific-clutter) and the CPU default chosen for ~20 minutes on 2 cores.
// One table for the `don` tool and the server.

#include <string>
#include <vector>

#include "absl/status/status.h"
#include "core/training/trainer.h"

namespace don::training {

std::vector<std::string> TrainingPresetNames();

/// Replaces *options with the preset's values (an empty name is cpu-default). INVALID_ARGUMENT
/// naming the known presets for an unknown name; UNIMPLEMENTED for the multi-object modes
/// (specific, consistent), which need samplers not built yet.
absl::Status ApplyTrainingPreset(const std::string& name, TrainerOptions* options);

}  // namespace don::training
