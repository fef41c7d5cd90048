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

/// One preset of the table: its name and what it is for. Its settings are what
/// ApplyTrainingPreset(name) sets.
struct TrainingPresetInfo {
  std::string name;
  std::string description;  ///< one sentence
  /// Multi-object pairs: needs scenes of at least two labelled objects (each scene's
  /// scene_info.yaml, or DatasetOptions::scene_labels).
  bool needs_scene_labels = false;
};

/// Every preset, the default (cpu-default) first. The one table `don train`, the server's
/// TrainingService and donctl list and accept.
const std::vector<TrainingPresetInfo>& TrainingPresets();
/// The names of TrainingPresets(), in order.
std::vector<std::string> TrainingPresetNames();
/// The preset an empty name means.
inline constexpr const char* kDefaultTrainingPreset = "cpu-default";

/// Replaces *options with the preset's values (an empty name is cpu-default; "paper" is an
/// alias of standard-so). INVALID_ARGUMENT naming the known presets for an unknown name.
absl::Status ApplyTrainingPreset(const std::string& name, TrainerOptions* options);

}  // namespace don::training
