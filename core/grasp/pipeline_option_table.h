#pragma once
// The numeric options of GraspPipelineOptions declared once: each with the name of its field,
// the flag a command line spells it with, its unit, its range and its help. Front ends build
// their flags and help from this table (`don grasp`), and ValidateGraspPipelineOptions checks
// every range here, so that a limit is written in one place.
//
// Values are stored in SI units (metres, degrees where the field says _deg); a flag shows a
// value in its own unit, flag value = field value * flag_scale (1e3 for a _mm flag).
//
// A pipeline config (`don grasp --pipeline-config FILE`, for experiments) is a flat YAML map
// from the table's flag names to values in the flag's unit, so that a line of the file reads as
// the flag does on a command line:
//   sample-radius-mm: 30    # planner.sample_radius_m = 0.030
//   look-closer: 1          # a switch: 0, 1, false or true
// PipelineConfigYaml writes every option this way; ApplyPipelineConfigYaml reads it back.
// Plain data and functions; thread-safe.

#include <filesystem>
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

/// OK when `field_value` (SI) is within `option`'s range (and finite); else INVALID_ARGUMENT
/// "<field> is <value>; it must be in [<min>, <max>]". For a front end to check a value before
/// it sets it (an integer field must not be given 1e30).
absl::Status CheckPipelineOptionValue(const PipelineOption& option, double field_value);

/// Sets the options that `yaml_text`, a pipeline config, names; the others keep their values.
/// INVALID_ARGUMENT, naming the line and the key, for: malformed YAML (with yaml-cpp's line and
/// column), a document that is not a map, an unknown key (with the nearest known one), a key
/// given twice, a value that is not a number (a whole number for an integer option; 0, 1, false
/// or true for a switch), or one outside the field's range (the message of
/// CheckPipelineOptionRanges). On error *options is unchanged.
absl::Status ApplyPipelineConfigYaml(const std::string& yaml_text, GraspPipelineOptions* options);

/// ApplyPipelineConfigYaml of the file at `path`, its messages prefixed with the path;
/// NOT_FOUND when there is no such file, INVALID_ARGUMENT when it cannot be read.
absl::Status LoadPipelineConfigFile(const std::filesystem::path& path,
                                    GraspPipelineOptions* options);

/// `options` as a pipeline config: every option of the table in table order, each after a
/// comment with its help, field and range (in the flag's unit), its value the shortest text
/// that ApplyPipelineConfigYaml reads back to the same field value.
std::string PipelineConfigYaml(const GraspPipelineOptions& options);

}  // namespace don::grasp
