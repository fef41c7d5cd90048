#include "tools/grasp_flags.h"

#include <cmath>
#include <cstdio>
#include <limits>
#include <string>

#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "core/common/status_macros.h"
#include "core/grasp/pipeline_option_table.h"
#include "core/sim/world.h"

namespace don::tools {
namespace {

constexpr double kAny = std::numeric_limits<double>::max();

// Metres as a flag's millimetres, "5,0".
std::string MillimetresText(const std::vector<double>& values_m) {
  std::vector<std::string> values_mm;
  for (const double value_m : values_m) values_mm.push_back(absl::StrFormat("%g", 1e3 * value_m));
  return absl::StrJoin(values_mm, ",");
}

// A list flag of millimetres into metres; the flag absent leaves *values_m as it is.
absl::Status ParseMillimetres(const Flags& flags, const std::string& name,
                              std::vector<double>* values_m) {
  if (!flags.Has(name)) return absl::OkStatus();
  values_m->clear();
  for (const std::string& text : flags.List(name)) {
    double value_mm = 0;
    if (!absl::SimpleAtod(text, &value_mm) || !std::isfinite(value_mm) || value_mm < 0) {
      return absl::InvalidArgumentError(
          absl::StrCat("--", name, ": '", text, "' is not a length in mm (>= 0)"));
    }
    values_m->push_back(value_mm / 1000.0);
  }
  return absl::OkStatus();
}

// --pipeline-config's file, then the table's flags over it: a flag given wins over the file.
absl::Status ApplyConfigAndTableFlags(const Flags& flags, grasp::GraspPipelineOptions* options) {
  if (!flags.String("pipeline-config").empty()) {
    const absl::Status loaded =
        grasp::LoadPipelineConfigFile(flags.String("pipeline-config"), options);
    if (!loaded.ok()) {
      return absl::Status(loaded.code(), absl::StrCat("--pipeline-config ", loaded.message()));
    }
  }
  for (const grasp::PipelineOption& option : grasp::PipelineOptionTable()) {
    if (!flags.Has(option.flag)) continue;
    DON_ASSIGN_OR_RETURN(const double value, flags.Double(option.flag, 0, -kAny, kAny));
    if (option.kind != grasp::PipelineOption::Kind::kNumber && value != std::round(value)) {
      return absl::InvalidArgumentError(absl::StrCat("--", option.flag, " needs a whole number"));
    }
    // Checked before it is set: an integer field cannot hold every double.
    const absl::Status in_range = grasp::CheckPipelineOptionValue(option, value / option.flag_scale);
    if (!in_range.ok()) {
      return absl::InvalidArgumentError(absl::StrCat("--", option.flag, ": ", in_range.message()));
    }
    option.set(*options, value / option.flag_scale);
  }
  return absl::OkStatus();
}

// Core's range error "<field> is ..." as "--<flag>: <field> is ..."; other statuses as they are.
absl::Status NamedByFlag(const absl::Status& valid) {
  for (const grasp::PipelineOption& option : grasp::PipelineOptionTable()) {
    if (absl::StartsWith(valid.message(), option.field + " ")) {
      return absl::InvalidArgumentError(absl::StrCat("--", option.flag, ": ", valid.message()));
    }
  }
  return valid;
}

}  // namespace

std::vector<FlagSpec> GraspFlags() {
  std::vector<FlagSpec> specs = {
      {"model", "FILE", "", "model weights (model.pt of a trained model folder), required"},
      {"reference-scene", "DIR", "", "collected scene of the reference frame, required"},
      {"reference-frame", "N", "0", "frame index of the reference image"},
      {"pixel", "U,V", "",
       "reference pixel (full resolution) or mask-centre; this or --reference-keypoint is "
       "required"},
      {"reference-keypoint", "NAME", "none", "reference pixel from a keypoint's true projection"},
      {"trial-objects", "A,B", "none",
       "other instances to place in turn (needs --reference-keypoint)"},
      {"distractors", "A,B", "none", "objects placed with the target in every trial"},
      {"trials", "N", "5", "trials with the target"},
      {"absent-trials", "N", "0", "trials without the target (right answer: NO_MATCH)"},
      {"deformation", "S", "0.6", "deformation strength, 0 (rigid) .. 1"},
      {"seed", "N", "100", "trial k uses seed N + k (GraspPoint simulated_trial.seed)"},
      {"threshold", "D", "1.5x the model's calibrated", "match threshold, descriptor distance"},
      {"views", "N", "4", "search views on the viewpoint ring"},
      {"reference-views", "N", "8",
       "average the reference descriptor over up to N frames of the reference scene that see the "
       "point (1: the reference image alone), as SetReference's max_views"},
      {"look-closer-mode", "M", "replace", "replace, mean or locate"},
      {"contact-depths-mm", "A,B", MillimetresText(grasp::GraspPlannerOptions().contact_depths_m),
       "fingertip depths beyond the contacts, tried in order"},
      {"axis-depths-mm", "A,B", MillimetresText(grasp::GraspPlannerOptions().axis_depths_m),
       "target-line seeds: the lines' depths under the target"},
      {"finger-pad-mm", "W,L", "20,20", "the simulated finger pad; 0,0: one ray at the tip"},
      {"camera-scale", "S", "1", "scale of the simulated camera's 640x480 images, (0, 1]"},
      {"oracle-matches", "0|1", "0", "diagnostic: the target's true pixel as every match"},
      {"out", "DIR", "none", "write images of the matches and each trial's cloud"},
      {"pipeline-config", "FILE", "none",
       "the options below from a YAML file, 'flag-name: value' in the flag's unit; flags given "
       "override it"},
      {"print-pipeline-config", "", "",
       "print the options below as such a file (defaults, --pipeline-config, flags) and exit"}};
  const grasp::GraspPipelineOptions defaults;
  for (const grasp::PipelineOption& option : grasp::PipelineOptionTable()) {
    specs.push_back({option.flag, option.kind == grasp::PipelineOption::Kind::kBool ? "0|1" : "X",
                     absl::StrFormat("%g", option.get(defaults) * option.flag_scale),
                     absl::StrCat(option.help, " [", option.field, "]")});
  }
  return specs;
}

absl::Status CheckPipelineFlags(const Flags& flags) {
  grasp::GraspPipelineOptions options;
  DON_RETURN_IF_ERROR(ApplyConfigAndTableFlags(flags, &options));
  DON_RETURN_IF_ERROR(NamedByFlag(grasp::CheckPipelineOptionRanges(options)));
  std::vector<double> values_m;
  DON_RETURN_IF_ERROR(ParseMillimetres(flags, "contact-depths-mm", &values_m));
  return ParseMillimetres(flags, "axis-depths-mm", &values_m);
}

absl::Status ApplyPipelineFlags(const Flags& flags, grasp::GraspPipelineOptions* options) {
  DON_RETURN_IF_ERROR(ApplyConfigAndTableFlags(flags, options));
  DON_RETURN_IF_ERROR(
      ParseMillimetres(flags, "contact-depths-mm", &options->planner.contact_depths_m));
  DON_RETURN_IF_ERROR(ParseMillimetres(flags, "axis-depths-mm", &options->planner.axis_depths_m));
  const std::string mode = flags.String("look-closer-mode", "replace");
  using Mode = grasp::LookCloserOptions::Mode;
  if (mode != "replace" && mode != "mean" && mode != "locate") {
    return absl::InvalidArgumentError(
        absl::StrFormat("--look-closer-mode '%s': expected replace, mean or locate", mode));
  }
  options->look_closer.mode = mode == "replace" ? Mode::kReplace
                              : mode == "mean"  ? Mode::kMean
                                                : Mode::kLocateOnly;
  return NamedByFlag(grasp::ValidateGraspPipelineOptions(*options));
}

absl::Status PrintPipelineConfig(const Flags& flags) {
  grasp::GraspPipelineOptions options;
  DON_RETURN_IF_ERROR(ApplyConfigAndTableFlags(flags, &options));
  DON_RETURN_IF_ERROR(NamedByFlag(grasp::CheckPipelineOptionRanges(options)));
  std::fputs(grasp::PipelineConfigYaml(options).c_str(), stdout);
  return absl::OkStatus();
}

absl::StatusOr<std::unique_ptr<robot::SimRobot>> MakeGraspRobot(const Flags& flags, uint32_t seed) {
  robot::SimRobotOptions options;
  options.seed = seed;
  DON_ASSIGN_OR_RETURN(const double scale, flags.Double("camera-scale", 1.0, 1e-3, 1.0));
  if (scale != 1.0) options.camera = options.camera.Scaled(scale);
  if (flags.Has("finger-pad-mm")) {
    const std::vector<std::string> pad = flags.List("finger-pad-mm");
    double width_mm = 0, length_mm = 0;
    if (pad.size() != 2 || !absl::SimpleAtod(pad[0], &width_mm) ||
        !absl::SimpleAtod(pad[1], &length_mm)) {
      return absl::InvalidArgumentError("--finger-pad-mm needs WIDTH,LENGTH in mm (e.g. 20,20)");
    }
    options.finger_pad_width_m = width_mm / 1000.0;
    options.finger_pad_length_m = length_mm / 1000.0;
  }
  DON_ASSIGN_OR_RETURN(std::unique_ptr<sim::SimWorld> world, sim::SimWorld::Create());
  return robot::SimRobot::Create(std::move(world), options);
}

}  // namespace don::tools
