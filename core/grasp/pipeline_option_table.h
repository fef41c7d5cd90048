#pragma once
// The numeric options of GraspPipelineOptions declared once: each with the name of its field,
// the flag a command line spells it with, its unit, its range and its help. Front ends build
// their flags and help from this table (`don grasp`), and ValidateGraspPipelineOptions checks
// every range here, so that a limit is written in one place.
//
// Values are stored in SI units (metres, degrees where the field says _deg); a flag shows a
// value in its own unit, flag value = field value * flag_scale (1e3 for a _mm flag).
// Plain data; thread-safe.

#include <functional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "core/grasp/grasp_pipeline.h"

namespace don::grasp {

struct PipelineOption {
  enum class Kind { kNumber, kInteger, kBool };
  std::string field;  ///< "planner.sample_radius_m": as in GraspPipelineOptions
  std::string flag;   ///< "sample-radius-mm": without the dashes
  Kind kind = Kind::kNumber;
  double flag_scale = 1.0;  ///< flag value = field value * flag_scale
  double min = 0, max = 0;  ///< the field's range (SI); booleans 0..1
  std::string help;
  std::function<double(const GraspPipelineOptions&)> get;
  std::function<void(GraspPipelineOptions&, double)> set;
};

/// Every option of the table, in help order.
const std::vector<PipelineOption>& PipelineOptionTable();

/// OK when every option of the table is within its range (integers whole); else
/// INVALID_ARGUMENT "<field> is <value>; it must be in [<min>, <max>]".
absl::Status CheckPipelineOptionRanges(const GraspPipelineOptions& options);

}  // namespace don::grasp
