#include "core/grasp/pipeline_option_table.h"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <iterator>
#include <set>
#include <type_traits>

#include "absl/status/statusor.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/common/status_macros.h"
#include "yaml-cpp/yaml.h"

namespace don::grasp {
namespace {

using Kind = PipelineOption::Kind;

// One row: the field (an lvalue of GraspPipelineOptions `o`), its flag, kind, flag scale,
// range (SI) and help.
#define DON_OPTION(field_, flag_, kind_, scale_, min_, max_, help_)                          \
  PipelineOption {                                                                          \
    #field_, flag_, kind_, scale_, min_, max_, help_,                                       \
        [](const GraspPipelineOptions& o) { return static_cast<double>(o.field_); },         \
        [](GraspPipelineOptions& o, double value) {                                          \
          o.field_ = static_cast<std::remove_reference_t<decltype(o.field_)>>(value);        \
        }                                                                                   \
  }

std::vector<PipelineOption> MakeTable() {
  constexpr double kMm = 1e3;
  return {
      // Search (steps 1-2).
      DON_OPTION(min_agreeing_views, "min-views", Kind::kInteger, 1, 1, kMaxAgreeingViews,
                 "views whose matches must agree on the point (triangulation inliers)"),
      DON_OPTION(search_min_height_m, "search-min-height-mm", Kind::kNumber, kMm, 0, 1,
                 "search matches only this far above the table (0: every pixel)"),
      DON_OPTION(triangulation.max_reprojection_px, "max-reprojection-px", Kind::kNumber, 1,
                 0.5, 1000, "triangulation inlier limit, pixels"),
      DON_OPTION(vote.enabled, "vote", Kind::kBool, 1, 0, 1,
                 "multi-view voting over the views' cost maps (core/grasp/multi_view_vote.h)"),
      DON_OPTION(vote.candidates_per_view, "vote-candidates", Kind::kInteger, 1, 1, 100,
                 "cost minima per view that stand for election"),
      DON_OPTION(vote.search_radius_px, "vote-radius-px", Kind::kNumber, 1, 0, 200,
                 "a view's cost is its lowest within this of the candidate's projection"),
      DON_OPTION(vote.skip_back_faces, "vote-skip-back-faces", Kind::kBool, 1, 0, 1,
                 "views that see a candidate's back face do not vote"),
      DON_OPTION(vote.mean_score, "vote-mean-score", Kind::kBool, 1, 0, 1,
                 "score: votes over the views that see the candidate (0: the plain sum)"),
      DON_OPTION(alternative_points, "alternative-points", Kind::kInteger, 1, 0, 8,
                 "where no grasp fits the located point, plan at up to N next points the views "
                 "agree on (0: off)"),
      DON_OPTION(alternative_exclusion_m, "alternative-exclusion-mm", Kind::kNumber, kMm, 0.001,
                 0.5, "an alternative point lies at least this far from the points tried"),
      // The closer look (step 2b).
      DON_OPTION(look_closer.enabled, "look-closer", Kind::kBool, 1, 0, 1,
                 "a second, closer view of the located point before planning"),
      DON_OPTION(look_closer.distance_m, "look-closer-distance-mm", Kind::kNumber, kMm, 0.15,
                 2.0, "the close view's distance from the point"),
      DON_OPTION(look_closer.search_radius_m, "look-closer-radius-mm", Kind::kNumber, kMm,
                 0.001, 0.3, "the close view searches within this of the point"),
      DON_OPTION(look_closer.min_elevation_deg, "look-closer-min-elevation-deg", Kind::kNumber,
                 1, 0, 90, "the close view's least elevation above the table"),
      DON_OPTION(look_closer.max_move_m, "look-closer-max-move-mm", Kind::kNumber, kMm, 0, 1,
                 "the close view's point is used only this near the located one"),
      DON_OPTION(look_closer.fuse, "look-closer-fuse", Kind::kBool, 1, 0, 1,
                 "fuse the close view into the planner's cloud"),
      // The cloud and the planner (step 3).
      DON_OPTION(crop_cloud_to_planner, "crop-cloud", Kind::kBool, 1, 0, 1,
                 "fuse only the cloud the planner uses (0: the whole scene; the same plans)"),
      DON_OPTION(planner.threads, "planner-threads", Kind::kInteger, 1, 1, 64,
                 "threads for smoothing and normals (the same plans)"),
      DON_OPTION(planner.sample_radius_m, "sample-radius-mm", Kind::kNumber, kMm, 0.001, 0.2,
                 "seeds within this of the target"),
      DON_OPTION(planner.max_samples, "max-samples", Kind::kInteger, 1, 1, 100000,
                 "at most this many seeds"),
      DON_OPTION(planner.normal_radius_m, "normal-radius-mm", Kind::kNumber, kMm, 0.001, 0.1,
                 "normal estimation radius"),
      DON_OPTION(planner.line_normal_radius_m, "line-normal-radius-mm", Kind::kNumber, kMm, 0,
                 0.1, "target lines' normal radius (0: the normal radius)"),
      DON_OPTION(planner.smooth_radius_m, "smooth-radius-mm", Kind::kNumber, kMm, 0, 0.05,
                 "moving-least-squares smoothing radius (0: off)"),
      DON_OPTION(planner.axis_directions, "axis-directions", Kind::kInteger, 1, 0, 180,
                 "target-line seed directions (0: point seeds only)"),
      DON_OPTION(planner.min_width_m, "min-width-mm", Kind::kNumber, kMm, 0, 0.08,
                 "narrowest grasp"),
      DON_OPTION(planner.wall_thickness_m, "wall-thickness-mm", Kind::kNumber, kMm, 0, 0.02,
                 "wall pinches: the assumed wall thickness (0: off)"),
      DON_OPTION(planner.wall_pinch_cost, "wall-pinch-cost", Kind::kNumber, 1, 0, 100,
                 "added to a wall pinch's cost"),
      DON_OPTION(planner.max_antipodal_deg, "max-antipodal-deg", Kind::kNumber, 1, 1, 89,
                 "most a contact normal may lean off the closing axis"),
      DON_OPTION(planner.antipodal_scale_deg, "antipodal-scale-deg", Kind::kNumber, 1, 0.1, 1000,
                 "cost scale of the antipodal angle"),
      DON_OPTION(planner.target_distance_scale_m, "target-distance-scale-mm", Kind::kNumber, kMm,
                 0.0001, 1, "cost scale of the distance from the target"),
      DON_OPTION(planner.approach_weight, "approach-weight", Kind::kNumber, 1, 0, 100,
                 "cost weight of the approach's angle from vertical"),
      DON_OPTION(planner.collision_margin_m, "collision-margin-mm", Kind::kNumber, kMm, 0, 0.02,
                 "clearance of the gripper from the cloud"),
      DON_OPTION(planner.contact_margin_m, "contact-margin-mm", Kind::kNumber, kMm, 0, 0.02,
                 "points this near a contact count as touched"),
      DON_OPTION(planner.min_pad_support_m, "min-pad-support-mm", Kind::kNumber, kMm, 0, 0.02,
                 "least seen face under a pad (0: off)"),
      DON_OPTION(planner.max_pad_normal_deg, "max-pad-normal-deg", Kind::kNumber, 1, 1, 90,
                 "most a pad's contact force may lean off the closing axis"),
      DON_OPTION(planner.pad_compliance_m, "pad-compliance-mm", Kind::kNumber, kMm, 0, 0.02,
                 "the pad's give"),
      DON_OPTION(planner.max_unobserved_fraction, "max-unobserved-fraction", Kind::kNumber, 1, 0,
                 1, "most of the fingers' volumes that no view saw (1: off)"),
      DON_OPTION(planner.pre_grasp_clearance_m, "pre-grasp-clearance-mm", Kind::kNumber, kMm, 0,
                 0.1, "the pre-shape's opening beyond the pair's width, each side"),
      // Execution and retries (step 4).
      DON_OPTION(max_attempts, "max-attempts", Kind::kInteger, 1, 1, 20,
                 "executions in all when a grasp does not hold (1: no retry)"),
      DON_OPTION(retry_min_distance_m, "retry-min-distance-mm", Kind::kNumber, kMm, 0, 1,
                 "a retry's pose differs by this much translation ..."),
      DON_OPTION(retry_min_angle_deg, "retry-min-angle-deg", Kind::kNumber, 1, 0, 180,
                 "... or this much rotation from the poses tried"),
      DON_OPTION(retry_rescan, "retry-rescan", Kind::kBool, 1, 0, 1,
                 "search and plan again before each retry"),
  };
}

#undef DON_OPTION

// OK when `field_value` (SI) is within `option`'s range.
absl::Status CheckRange(const PipelineOption& option, double field_value) {
  if (std::isfinite(field_value) && field_value >= option.min && field_value <= option.max) {
    return absl::OkStatus();
  }
  return absl::InvalidArgumentError(absl::StrFormat(
      "%s is %g; it must be in [%g, %g]", option.field, field_value, option.min, option.max));
}

// "line N: " of a node of a parsed document (yaml-cpp counts from 0), or "" when it has none.
std::string LineOf(const YAML::Node& node) {
  const YAML::Mark mark = node.Mark();
  return mark.is_null() ? "" : absl::StrFormat("line %d: ", mark.line + 1);
}

// Levenshtein distance, for the nearest known key.
size_t EditDistance(const std::string& a, const std::string& b) {
  std::vector<size_t> row(b.size() + 1);
  for (size_t j = 0; j <= b.size(); ++j) row[j] = j;
  for (size_t i = 1; i <= a.size(); ++i) {
    size_t diagonal = row[0];
    row[0] = i;
    for (size_t j = 1; j <= b.size(); ++j) {
      const size_t above = row[j];
      row[j] = std::min({row[j] + 1, row[j - 1] + 1, diagonal + (a[i - 1] != b[j - 1])});
      diagonal = above;
    }
  }
  return row[b.size()];
}

// The message for a key that is no option's flag: with the flag of the field it names, or the
// nearest flag when it is a few edits away.
std::string UnknownKeyMessage(const std::string& key) {
  const PipelineOption* nearest = nullptr;
  size_t nearest_distance = std::max<size_t>(2, key.size() / 3) + 1;
  for (const PipelineOption& option : PipelineOptionTable()) {
    if (key == option.field) {
      nearest = &option;
      break;
    }
    const size_t distance = EditDistance(key, option.flag);
    if (distance < nearest_distance) {
      nearest = &option;
      nearest_distance = distance;
    }
  }
  return absl::StrCat("unknown key '", key, "'",
                      nearest ? absl::StrCat(" (did you mean '", nearest->flag, "'?)")
                              : " (not an option of the pipeline table)");
}

// A config value in the flag's unit: a number; a whole one for an integer option; 0, 1, false
// or true for a switch.
absl::StatusOr<double> ParseFlagValue(const PipelineOption& option, const YAML::Node& value) {
  if (!value.IsScalar()) {
    return absl::InvalidArgumentError(absl::StrCat(
        option.flag, ": expected ", option.kind == Kind::kBool ? "0, 1, false or true" : "a number",
        value.IsNull() ? ", got nothing" : ", got a list or map"));
  }
  const std::string& text = value.Scalar();
  if (option.kind == Kind::kBool) {
    if (text == "0" || text == "false") return 0.0;
    if (text == "1" || text == "true") return 1.0;
    return absl::InvalidArgumentError(
        absl::StrCat(option.flag, ": '", text, "' is not 0, 1, false or true"));
  }
  double flag_value = 0;
  if (!absl::SimpleAtod(text, &flag_value)) {
    return absl::InvalidArgumentError(absl::StrCat(option.flag, ": '", text, "' is not a number"));
  }
  if (option.kind == Kind::kInteger && flag_value != std::round(flag_value)) {
    return absl::InvalidArgumentError(
        absl::StrCat(option.flag, ": '", text, "' is not a whole number"));
  }
  return flag_value;
}

// One entry of a config over *options: the option its key names, its value, the range check.
absl::Status ApplyConfigEntry(const YAML::Node& key, const YAML::Node& value,
                              std::set<std::string>* seen, GraspPipelineOptions* options) {
  const std::string name = key.IsScalar() ? key.Scalar() : "";
  const auto option = std::find_if(PipelineOptionTable().begin(), PipelineOptionTable().end(),
                                   [&name](const PipelineOption& o) { return o.flag == name; });
  if (option == PipelineOptionTable().end()) {
    return absl::InvalidArgumentError(LineOf(key) + UnknownKeyMessage(name));
  }
  if (!seen->insert(name).second) {
    return absl::InvalidArgumentError(absl::StrCat(LineOf(key), name, " is given twice"));
  }
  absl::StatusOr<double> flag_value = ParseFlagValue(*option, value);
  if (!flag_value.ok()) {
    return absl::InvalidArgumentError(LineOf(key) + std::string(flag_value.status().message()));
  }
  // Checked before it is set: an integer field cannot hold every double.
  const double field_value = *flag_value / option->flag_scale;
  const absl::Status in_range = CheckRange(*option, field_value);
  if (!in_range.ok()) {
    return absl::InvalidArgumentError(absl::StrCat(LineOf(key), name, ": ", in_range.message()));
  }
  option->set(*options, field_value);
  return absl::OkStatus();
}

// The flag-unit text of `option`'s value: the fewest decimals (no exponent) that read back to
// the same field value.
std::string FlagValueText(const PipelineOption& option, const GraspPipelineOptions& options) {
  const double field_value = option.get(options);
  const double flag_value = field_value * option.flag_scale;
  GraspPipelineOptions read_back = options;
  for (int decimals = 0; decimals <= 17; ++decimals) {
    const std::string text = absl::StrFormat("%.*f", decimals, flag_value);
    double parsed = 0;
    if (!absl::SimpleAtod(text, &parsed)) continue;
    option.set(read_back, parsed / option.flag_scale);
    if (option.get(read_back) == field_value) return text;
  }
  return absl::StrFormat("%.17g", flag_value);
}

}  // namespace

const std::vector<PipelineOption>& PipelineOptionTable() {
  static const std::vector<PipelineOption>* table = new std::vector<PipelineOption>(MakeTable());
  return *table;
}

absl::Status CheckPipelineOptionValue(const PipelineOption& option, double field_value) {
  return CheckRange(option, field_value);
}

absl::Status CheckPipelineOptionRanges(const GraspPipelineOptions& options) {
  for (const PipelineOption& option : PipelineOptionTable()) {
    DON_RETURN_IF_ERROR(CheckRange(option, option.get(options)));
  }
  return absl::OkStatus();
}

absl::Status ApplyPipelineConfigYaml(const std::string& yaml_text, GraspPipelineOptions* options) {
  YAML::Node root;
  try {
    root = YAML::Load(yaml_text);
  } catch (const YAML::Exception& e) {
    return absl::InvalidArgumentError(
        e.mark.is_null() ? absl::StrCat("invalid YAML: ", e.msg)
                         : absl::StrFormat("line %d, column %d: invalid YAML: %s", e.mark.line + 1,
                                           e.mark.column + 1, e.msg));
  }
  if (root.IsNull()) return absl::OkStatus();  // empty, or only comments
  if (!root.IsMap()) {
    return absl::InvalidArgumentError(
        LineOf(root) + "expected a map of option flags to values, e.g. 'sample-radius-mm: 30'");
  }
  GraspPipelineOptions configured = *options;
  std::set<std::string> seen;
  for (const auto& entry : root) {
    DON_RETURN_IF_ERROR(ApplyConfigEntry(entry.first, entry.second, &seen, &configured));
  }
  *options = std::move(configured);
  return absl::OkStatus();
}

absl::Status LoadPipelineConfigFile(const std::filesystem::path& path,
                                    GraspPipelineOptions* options) {
  std::error_code error;
  if (!std::filesystem::exists(path, error)) {
    return absl::NotFoundError(absl::StrCat(path.string(), ": no such pipeline config file"));
  }
  std::ifstream in;
  if (std::filesystem::is_regular_file(path, error)) in.open(path);
  if (!in.is_open() || !in) {
    return absl::InvalidArgumentError(absl::StrCat(path.string(), ": cannot read it as a file"));
  }
  const std::string text{std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
  const absl::Status applied = ApplyPipelineConfigYaml(text, options);
  if (applied.ok()) return applied;
  return absl::Status(applied.code(), absl::StrCat(path.string(), ": ", applied.message()));
}

std::string PipelineConfigYaml(const GraspPipelineOptions& options) {
  std::string yaml =
      "# Grasp pipeline options (core/grasp/pipeline_option_table.h). Each key is a `don grasp`\n"
      "# flag, its value in the flag's unit; a key left out keeps its default.\n";
  for (const PipelineOption& option : PipelineOptionTable()) {
    const std::string range = option.kind == Kind::kBool
                                  ? "0 or 1"
                                  : absl::StrFormat("%g to %g", option.min * option.flag_scale,
                                                    option.max * option.flag_scale);
    absl::StrAppend(&yaml, "\n# ", option.help, " [", option.field, "; ", range, "]\n", option.flag,
                    ": ", FlagValueText(option, options), "\n");
  }
  return yaml;
}

}  // namespace don::grasp
