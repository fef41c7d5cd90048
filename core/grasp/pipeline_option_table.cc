#include "core/grasp/pipeline_option_table.h"

#include <cmath>
#include <type_traits>

#include "absl/strings/str_format.h"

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

}  // namespace

const std::vector<PipelineOption>& PipelineOptionTable() {
  static const std::vector<PipelineOption>* table = new std::vector<PipelineOption>(MakeTable());
  return *table;
}

absl::Status CheckPipelineOptionRanges(const GraspPipelineOptions& options) {
  for (const PipelineOption& option : PipelineOptionTable()) {
    const double value = option.get(options);
    if (!(std::isfinite(value) && value >= option.min && value <= option.max)) {
      return absl::InvalidArgumentError(absl::StrFormat("%s is %g; it must be in [%g, %g]",
                                                        option.field, value, option.min,
                                                        option.max));
    }
  }
  return absl::OkStatus();
}

}  // namespace don::grasp
