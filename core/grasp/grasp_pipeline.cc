#include "core/grasp/grasp_pipeline.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/common/status_macros.h"
#include "core/grasp/pipeline_option_table.h"
#include "opencv2/imgproc.hpp"

namespace don::grasp {
namespace {

double SecondsSince(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

// The matcher's pixel must lie in the image: INVALID_ARGUMENT otherwise.
absl::Status CheckMatchInImage(const PixelMatch& match, const geometry::PinholeCamera& camera) {
  if (match.uv.allFinite() && camera.Contains(match.uv)) return absl::OkStatus();
  return absl::InvalidArgumentError(
      absl::StrFormat("matcher returned pixel (%.1f, %.1f) outside the %dx%d image", match.uv.x(),
                      match.uv.y(), camera.width(), camera.height()));
}

}  // namespace

const char* GraspPointResultName(GraspPointResult result) {
  switch (result) {
    case GraspPointResult::kMatchFound:
      return "MATCH_FOUND";
    case GraspPointResult::kNoMatch:
      return "NO_MATCH";
    case GraspPointResult::kDepthInvalid:
      return "DEPTH_INVALID";
    case GraspPointResult::kNoGrasp:
      return "NO_GRASP";
  }
  return "UNKNOWN";
}

absl::Status ValidateGraspPipelineOptions(const GraspPipelineOptions& options) {
  if (options.viewpoints_X_WC.empty()) {
    return absl::InvalidArgumentError("GraspPipeline needs at least one viewpoint");
  }
  for (size_t i = 0; i < options.viewpoints_X_WC.size(); ++i) {
    if (!options.viewpoints_X_WC[i].matrix().allFinite()) {
      return absl::InvalidArgumentError(absl::StrFormat("viewpoint %d is not finite", i));
    }
  }
  if (!(std::isfinite(options.match_threshold) && options.match_threshold > 0)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("match_threshold is %g; it must be > 0", options.match_threshold));
  }
  for (const double depth_m : options.planner.contact_depths_m) {
    if (!(depth_m >= 0 && depth_m < 0.045)) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "planner.contact_depths_m holds %g; each must be in [0, 0.045)", depth_m));
    }
  }
  return CheckPipelineOptionRanges(options);
}

absl::StatusOr<GraspPipeline> GraspPipeline::Create(const GraspPipelineOptions& options) {
  DON_RETURN_IF_ERROR(ValidateGraspPipelineOptions(options));
  return GraspPipeline(options);
}

int NextRetryCandidate(const GraspPlan& plan, const std::vector<GraspAttempt>& attempts,
                       double min_distance_m, double min_angle_deg, int scan) {
  const double min_angle_rad = min_angle_deg * M_PI / 180.0;
  for (size_t i = 0; i < plan.feasible.size(); ++i) {
    const geometry::RigidTransform& X = plan.feasible[i].X_WG;
    bool distinct = true;
    for (const GraspAttempt& attempt : attempts) {
      if (attempt.scan == scan && attempt.candidate == static_cast<int>(i)) {
        distinct = false;
        break;
      }
      const double distance = (X.translation() - attempt.X_WG.translation()).norm();
      const double angle =
          Eigen::AngleAxisd(X.linear().transpose() * attempt.X_WG.linear()).angle();
      if (distance < min_distance_m && angle < min_angle_rad) {
        distinct = false;
        break;
      }
    }
    if (distinct) return static_cast<int>(i);
  }
  return -1;
}

cv::Mat AboveTableMask(const cv::Mat& depth_mm, const geometry::PinholeCamera& camera,
                       const geometry::RigidTransform& X_WC, double min_z_W) {
  cv::Mat mask(depth_mm.size(), CV_8UC1, cv::Scalar(0));
  if (depth_mm.type() != CV_16UC1) return mask;
  const Eigen::Matrix3d R = X_WC.linear();
  const Eigen::Vector3d t = X_WC.translation();
  for (int v = 0; v < depth_mm.rows; ++v) {
    const uint16_t* depth = depth_mm.ptr<uint16_t>(v);
    uint8_t* out = mask.ptr<uint8_t>(v);
    for (int u = 0; u < depth_mm.cols; ++u) {
      if (depth[u] == 0) continue;
      const Eigen::Vector3d p_W =
          R * camera.BackProject(Eigen::Vector2d(u, v), depth[u] * 1e-3) + t;
      if (p_W.z() >= min_z_W) out[u] = 255;
    }
  }
  cv::morphologyEx(mask, mask, cv::MORPH_OPEN, cv::Mat::ones(3, 3, CV_8U));
  return mask;
}

namespace {

// A view's observation of the target at pixel uv, with its depth there, appended to `into`.
absl::Status Observe(const GraspPipelineOptions& o, const geometry::PinholeCamera& camera,
                     const robot::RgbdFrame& frame, const Eigen::Vector2d& uv, double distance,
                     ViewMatch& view, std::vector<TriangulationView>& into) {
  view.p_W_depth.reset();
  view.depth_detail.clear();
  auto depth = DepthAtMatch(frame.depth_mm, camera, frame.X_WC, uv, o.depth);
  if (depth.ok()) {
    view.p_W_depth = depth->p_W;
  } else if (depth.status().code() == absl::StatusCode::kFailedPrecondition) {
    view.depth_detail = std::string(depth.status().message());
  } else {
    return depth.status();
  }
  TriangulationView observation;
  observation.camera = camera;
  observation.X_WC = frame.X_WC;
  observation.uv = uv;
  observation.p_W_depth = view.p_W_depth;
  observation.match_distance = distance;
  view.observation = static_cast<int>(into.size());
  into.push_back(observation);
  return absl::OkStatus();
}

// Step 1, search: visit, capture, match; every view into outcome.views and `frames`, the
// accepted matches' observations into `observations`.
absl::Status SearchViews(const GraspPipelineOptions& o, robot::Robot& robot, const Matcher& matcher,
                         const geometry::PinholeCamera& camera, GraspPointOutcome& outcome,
                         std::vector<robot::RgbdFrame>& frames,
                         std::vector<TriangulationView>& observations) {
  using Clock = std::chrono::steady_clock;
  for (const geometry::RigidTransform& X_WC : o.viewpoints_X_WC) {
    auto start = Clock::now();
    DON_RETURN_IF_ERROR(robot.MoveCamera(X_WC));
    DON_ASSIGN_OR_RETURN(robot::RgbdFrame frame, robot.Capture());
    outcome.latency.capture_s += SecondsSince(start);

    start = Clock::now();
    ViewMatch view;
    view.X_WC = frame.X_WC;  // the pose the robot reports for the capture
    cv::Mat search_mask;
    view.search_pixels = frame.rgb.rows * frame.rgb.cols;
    if (o.search_min_height_m > 0) {
      search_mask = AboveTableMask(frame.depth_mm, camera, frame.X_WC,
                                   o.planner.table_height_m + o.search_min_height_m);
      view.search_pixels = cv::countNonZero(search_mask);
    }
    if (!search_mask.empty() && view.search_pixels < std::max(1, o.min_search_pixels)) {
      view.search_pixels = 0;
      view.match.distance = std::numeric_limits<double>::infinity();
      outcome.latency.matching_s += SecondsSince(start);
      outcome.views.push_back(std::move(view));
      frames.push_back(std::move(frame));
      continue;
    }
    DON_ASSIGN_OR_RETURN(PixelMatch match, matcher(frame.rgb, search_mask));
    DON_RETURN_IF_ERROR(CheckMatchInImage(match, camera));
    view.match = match;
    view.accepted = match.distance <= o.match_threshold;
    if (view.accepted) {
      DON_RETURN_IF_ERROR(Observe(o, camera, frame, match.uv, match.distance, view, observations));
    }
    const double inference_s = std::clamp(match.inference_s, 0.0, SecondsSince(start));
    outcome.latency.inference_s += inference_s;
    outcome.latency.matching_s += SecondsSince(start) - inference_s;
    outcome.views.push_back(std::move(view));
    frames.push_back(std::move(frame));
  }
  return absl::OkStatus();
}

// No view matched: why, into outcome.
void ReportNoMatch(const GraspPipelineOptions& o, GraspPointOutcome& outcome) {
  outcome.result = GraspPointResult::kNoMatch;
  double best = std::numeric_limits<double>::infinity();
  int searched = 0;
  for (const ViewMatch& view : outcome.views) {
    best = std::min(best, view.match.distance);
    searched += view.search_pixels > 0;
  }
  outcome.detail =
      searched == 0
          ? absl::StrFormat("no match: no view has an object above the table (%d views)",
                            outcome.views.size())
          : absl::StrFormat("no match: best distance %.4g over %d searched views > threshold %.4g",
                            best, searched, o.match_threshold);
}

// The views as VoteForPoint takes them: pose, depth, and the searched views' cost maps.
std::vector<VoteView> VoteViewsOf(const std::vector<robot::RgbdFrame>& frames,
                                  const std::vector<ViewMatch>& views) {
  std::vector<VoteView> vote_views(frames.size());
  for (size_t i = 0; i < frames.size(); ++i) {
    vote_views[i].X_WC = frames[i].X_WC;
    vote_views[i].depth_mm = frames[i].depth_mm;
    if (views[i].search_pixels == 0) continue;
    vote_views[i].cost_map = views[i].match.cost_map;
    vote_views[i].cost_map_scale = views[i].match.cost_map_scale;
    vote_views[i].best_uv = views[i].match.uv;
  }
  return vote_views;
}

int AgreeingViewsNeeded(const GraspPipelineOptions& o) {
  return std::min<int>(std::max(1, o.min_agreeing_views),
                       static_cast<int>(o.viewpoints_X_WC.size()));
}

// Step 2, the 3D point: the target counts as there when enough views agree on one point (see
// below). True with outcome.point set; false with outcome.result saying why not.
absl::StatusOr<bool> LocatePoint(const GraspPipelineOptions& o,
                                 const geometry::PinholeCamera& camera,
                                 const std::vector<robot::RgbdFrame>& frames,
                                 const std::vector<TriangulationView>& observations,
                                 GraspPointOutcome& outcome) {
  // 2. 3D point: the target counts as there when enough views agree on one point, either their
  // own best matches (triangulation inliers) or, with voting, the views supporting the vote's
  // winner; with voting the point is then where the views' costs agree.
  using Clock = std::chrono::steady_clock;
  auto start = Clock::now();
  auto point = Triangulate(observations, o.triangulation);
  outcome.latency.triangulation_s = SecondsSince(start);
  if (!point.ok() && point.status().code() != absl::StatusCode::kFailedPrecondition) {
    return point.status();
  }
  const int needed = AgreeingViewsNeeded(o);
  const bool own_matches_agree =
      point.ok() && static_cast<int>(point->inlier_views.size()) >= needed;
  bool vote_supported = false;
  if (o.vote.enabled) {
    start = Clock::now();
    auto vote = VoteForPoint(VoteViewsOf(frames, outcome.views), camera, o.match_threshold,
                             o.depth, o.vote);
    outcome.latency.matching_s += SecondsSince(start);
    if (!vote.ok() && vote.status().code() != absl::StatusCode::kNotFound) return vote.status();
    if (vote.ok()) {
      vote_supported = vote->best.supporting_views >= needed;
      std::vector<ViewMatch> voted_views = outcome.views;
      std::vector<TriangulationView> voted;
      for (size_t i = 0; i < frames.size(); ++i) {
        voted_views[i].observation = -1;
        if (!vote->uv[i]) continue;
        voted_views[i].voted_uv = vote->uv[i];
        DON_RETURN_IF_ERROR(
            Observe(o, camera, frames[i], *vote->uv[i], vote->cost[i], voted_views[i], voted));
      }
      if (!voted.empty()) {  // (the winner's own view votes for it, so never empty in practice)
        start = Clock::now();
        auto voted_point = Triangulate(voted, o.triangulation);
        outcome.latency.triangulation_s += SecondsSince(start);
        if (!voted_point.ok() &&
            voted_point.status().code() != absl::StatusCode::kFailedPrecondition) {
          return voted_point.status();
        }
        if ((own_matches_agree || vote_supported) && voted_point.ok() &&
            static_cast<int>(voted_point->inlier_views.size()) >= needed) {
          point = std::move(voted_point);
          outcome.views = std::move(voted_views);
        }
      }
      outcome.vote = *std::move(vote);
    }
  }
  if (!own_matches_agree && !vote_supported) {
    if (!point.ok()) {
      outcome.result = GraspPointResult::kDepthInvalid;
      outcome.detail = absl::StrFormat("%d matched view(s), no 3D point: %s", observations.size(),
                                       point.status().message());
      return false;
    }
    outcome.result = GraspPointResult::kNoMatch;
    outcome.detail = absl::StrFormat(
        "no match: %d view(s) matched under the threshold but only %d agree on one 3D point "
        "(need %d); the target is probably not in view",
        observations.size(), point->inlier_views.size(), needed);
    return false;
  }
  if (!point.ok() || static_cast<int>(point->inlier_views.size()) < needed) {
    // Supported by the vote, but its pixels do not triangulate to one point either.
    outcome.result = GraspPointResult::kDepthInvalid;
    outcome.detail = "the vote's pixels do not triangulate to one point";
    return false;
  }
  outcome.p_W = point->p_W;
  outcome.point = *std::move(point);
  return true;
}

// GraspPipelineOptions::alternative_points: the vote's winner away from `excluded_W`, when
// enough views support it and its pixels triangulate to one point; true with outcome's point,
// views and vote replaced by it, false with outcome unchanged.
absl::StatusOr<bool> LocateAlternative(const GraspPipelineOptions& o,
                                       const geometry::PinholeCamera& camera,
                                       const std::vector<robot::RgbdFrame>& frames,
                                       const std::vector<Eigen::Vector3d>& excluded_W,
                                       GraspPointOutcome& outcome) {
  using Clock = std::chrono::steady_clock;
  auto start = Clock::now();
  auto vote = VoteForPoint(VoteViewsOf(frames, outcome.views), camera, o.match_threshold, o.depth,
                           o.vote, excluded_W, o.alternative_exclusion_m);
  outcome.latency.matching_s += SecondsSince(start);
  if (!vote.ok()) {
    if (vote.status().code() == absl::StatusCode::kNotFound) return false;
    return vote.status();
  }
  const int needed = AgreeingViewsNeeded(o);
  if (vote->best.supporting_views < needed) return false;
  std::vector<ViewMatch> voted_views = outcome.views;
  std::vector<TriangulationView> voted;
  for (size_t i = 0; i < frames.size(); ++i) {
    voted_views[i].observation = -1;
    voted_views[i].voted_uv.reset();
    if (!vote->uv[i]) continue;
    voted_views[i].voted_uv = vote->uv[i];
    DON_RETURN_IF_ERROR(
        Observe(o, camera, frames[i], *vote->uv[i], vote->cost[i], voted_views[i], voted));
  }
  start = Clock::now();
  auto point = Triangulate(voted, o.triangulation);
  outcome.latency.triangulation_s += SecondsSince(start);
  if (!point.ok()) {
    if (point.status().code() == absl::StatusCode::kFailedPrecondition) return false;
    return point.status();
  }
  if (static_cast<int>(point->inlier_views.size()) < needed) return false;
  outcome.views = std::move(voted_views);
  outcome.vote = *std::move(vote);
  outcome.p_W = point->p_W;
  outcome.point = *std::move(point);
  outcome.detail.clear();  // the previous point's NO_GRASP reason: in points_without_grasp
  return true;
}

// Step 2b: a second, closer look at the located point (LookCloserOptions); the close frame
// joins `frames` when fused.
absl::Status LookCloser(const GraspPipelineOptions& o, robot::Robot& robot, const Matcher& matcher,
                        const geometry::PinholeCamera& camera, GraspPointOutcome& outcome,
                        std::vector<robot::RgbdFrame>& frames) {
  using Clock = std::chrono::steady_clock;
  const LookCloserOptions& lc = o.look_closer;
  LookCloserView closer;
  closer.p_W_before = outcome.p_W;
  Eigen::Vector3d direction = Eigen::Vector3d::Zero();
  for (const ViewMatch& view : outcome.views) {
    if (view.observation < 0) continue;
    if (std::find(outcome.point->inlier_views.begin(), outcome.point->inlier_views.end(),
                  view.observation) == outcome.point->inlier_views.end()) {
      continue;
    }
    direction += (view.X_WC.translation() - outcome.p_W).normalized();
  }
  if (direction.norm() < 1e-6) direction = Eigen::Vector3d::UnitZ();
  direction.normalize();
  const double min_sin = std::sin(lc.min_elevation_deg * M_PI / 180.0);
  if (direction.z() < min_sin) {
    Eigen::Vector3d horizontal(direction.x(), direction.y(), 0);
    if (horizontal.norm() < 1e-6) horizontal = Eigen::Vector3d::UnitX();
    direction = std::sqrt(1 - min_sin * min_sin) * horizontal.normalized() +
                min_sin * Eigen::Vector3d::UnitZ();
  }
  const geometry::RigidTransform X_WC =
      geometry::LookAt(outcome.p_W + lc.distance_m * direction, outcome.p_W);
  auto start = Clock::now();
  const absl::Status moved = robot.MoveCamera(X_WC);
  if (!moved.ok() && moved.code() != absl::StatusCode::kInvalidArgument) return moved;
  if (!moved.ok()) {
    closer.detail = std::string(moved.message());
    outcome.latency.capture_s += SecondsSince(start);
  } else {
    DON_ASSIGN_OR_RETURN(robot::RgbdFrame frame, robot.Capture());
    outcome.latency.capture_s += SecondsSince(start);
    start = Clock::now();
    closer.X_WC = frame.X_WC;
    const Eigen::Vector3d p_C = frame.X_WC.inverse() * outcome.p_W;
    const Eigen::Vector2d centre = camera.Project(p_C);
    const double radius_px = camera.fx() * lc.search_radius_m / std::max(p_C.z(), 0.05);
    cv::Mat mask(frame.rgb.size(), CV_8UC1, cv::Scalar(0));
    cv::circle(mask,
               cv::Point(static_cast<int>(std::lround(centre.x())),
                         static_cast<int>(std::lround(centre.y()))),
               static_cast<int>(std::lround(radius_px)), cv::Scalar(255), cv::FILLED);
    if (o.search_min_height_m > 0) {
      cv::Mat above = AboveTableMask(frame.depth_mm, camera, frame.X_WC,
                                     o.planner.table_height_m + o.search_min_height_m);
      cv::bitwise_and(mask, above, mask);
    }
    if (cv::countNonZero(mask) == 0) {
      closer.detail = "nothing above the table around the point";
    } else {
      DON_ASSIGN_OR_RETURN(PixelMatch match, matcher(frame.rgb, mask));
      DON_RETURN_IF_ERROR(CheckMatchInImage(match, camera));
      const double inference_s = std::clamp(match.inference_s, 0.0, SecondsSince(start));
      outcome.latency.inference_s += inference_s;
      closer.match = match;
      auto depth = DepthAtMatch(frame.depth_mm, camera, frame.X_WC, match.uv, o.depth);
      if (depth.ok()) {
        closer.p_W_depth = depth->p_W;
      } else if (depth.status().code() != absl::StatusCode::kFailedPrecondition) {
        return depth.status();
      }
      if (!closer.p_W_depth) {
        closer.detail = "no depth at the close view's match";
      } else if ((*closer.p_W_depth - outcome.p_W).norm() > lc.max_move_m) {
        closer.detail = "the close view's point is too far from the located point";
      } else if (lc.mode != LookCloserOptions::Mode::kLocateOnly) {
        closer.used = true;
        outcome.p_W = lc.mode == LookCloserOptions::Mode::kReplace
                          ? *closer.p_W_depth
                          : 0.5 * (outcome.p_W + *closer.p_W_depth);
      }
      outcome.latency.matching_s += SecondsSince(start) - inference_s;
    }
    if (lc.fuse) frames.push_back(std::move(frame));
  }
  outcome.closer = std::move(closer);
  return absl::OkStatus();
}

// Step 3: the grasp, planned on the fused cloud of all `frames`.
absl::Status PlanOnFusedCloud(const GraspPipelineOptions& o, const geometry::PinholeCamera& camera,
                              std::vector<robot::RgbdFrame> frames, GraspPointOutcome& outcome) {
  // 3. Grasp on the fused cloud of all views: only the part the planner uses
  // (crop_cloud_to_planner): whole voxels within its radius of the point and above the table.
  using Clock = std::chrono::steady_clock;
  const auto start = Clock::now();
  PointCloudOptions cloud_options = o.cloud;
  if (o.crop_cloud_to_planner) {
    const double voxel_diagonal = std::sqrt(3.0) * cloud_options.voxel_size_m;
    const double radius = PlannerCloudRadius(o.planner) + voxel_diagonal;
    if (cloud_options.crop_radius_m <= 0 || cloud_options.crop_radius_m > radius) {
      cloud_options.crop_centre_W = outcome.p_W;
      cloud_options.crop_radius_m = radius;
    }
    constexpr double kInf = std::numeric_limits<double>::infinity();
    const Eigen::AlignedBox3d above_table(
        Eigen::Vector3d(
            -kInf, -kInf,
            o.planner.table_height_m + o.planner.table_crop_m - cloud_options.voxel_size_m),
        Eigen::Vector3d::Constant(kInf));
    cloud_options.crop_W =
        cloud_options.crop_W ? cloud_options.crop_W->intersection(above_table) : above_table;
  }
  DON_ASSIGN_OR_RETURN(std::vector<Eigen::Vector3f> cloud_W,
                       FusePointCloud(frames, camera, cloud_options));
  DepthViews views;
  views.camera = camera;
  views.frames = std::move(frames);
  auto plan = PlanGrasp(cloud_W, outcome.p_W, o.planner, &views);
  outcome.latency.planning_s = SecondsSince(start);
  outcome.cloud_W = std::move(cloud_W);
  if (!plan.ok()) {
    if (plan.status().code() != absl::StatusCode::kNotFound) return plan.status();
    outcome.result = GraspPointResult::kNoGrasp;
    outcome.detail = std::string(plan.status().message());
    return absl::OkStatus();
  }
  outcome.X_WG = plan->X_WG;
  outcome.plan = *std::move(plan);
  outcome.result = GraspPointResult::kMatchFound;
  return absl::OkStatus();
}

}  // namespace

absl::Status GraspPipeline::Locate(robot::Robot& robot, const Matcher& matcher,
                                   GraspPointOutcome& outcome) const {
  const geometry::PinholeCamera camera = robot.camera();
  // 1. Search: visit, capture, match.
  std::vector<robot::RgbdFrame> frames;
  std::vector<TriangulationView> observations;
  DON_RETURN_IF_ERROR(SearchViews(options_, robot, matcher, camera, outcome, frames, observations));
  if (observations.empty()) {
    ReportNoMatch(options_, outcome);
    return absl::OkStatus();
  }
  // 2. The 3D point.
  DON_ASSIGN_OR_RETURN(const bool located,
                       LocatePoint(options_, camera, frames, observations, outcome));
  if (!located) return absl::OkStatus();
  // 2b. A second, closer look at the located point.
  if (options_.look_closer.enabled) {
    DON_RETURN_IF_ERROR(LookCloser(options_, robot, matcher, camera, outcome, frames));
  }
  // 3. The grasp.
  if (options_.alternative_points <= 0 || !options_.vote.enabled) {
    return PlanOnFusedCloud(options_, camera, std::move(frames), outcome);
  }
  // 3b. Where no grasp fits, the next points the views agree on (alternative_points).
  DON_RETURN_IF_ERROR(PlanOnFusedCloud(options_, camera, frames, outcome));
  if (outcome.result != GraspPointResult::kNoGrasp) return absl::OkStatus();
  const GraspPointOutcome first = outcome;
  std::vector<Eigen::Vector3d> tried;
  std::vector<GraspPointOutcome::PointWithoutGrasp> given_up;
  for (int k = 0; k <= options_.alternative_points; ++k) {
    given_up.push_back({outcome.p_W, outcome.detail});
    tried.push_back(outcome.p_W);
    if (k == options_.alternative_points) break;
    DON_ASSIGN_OR_RETURN(const bool found,
                         LocateAlternative(options_, camera, frames, tried, outcome));
    if (!found) break;
    const double planned_s = outcome.latency.planning_s;
    DON_RETURN_IF_ERROR(PlanOnFusedCloud(options_, camera, frames, outcome));
    outcome.latency.planning_s += planned_s;
    if (outcome.result != GraspPointResult::kNoGrasp) break;
  }
  if (outcome.result == GraspPointResult::kNoGrasp) {
    // Every point failed: report the best one, as without alternatives, with the others listed.
    const GraspPointLatency latency = outcome.latency;
    outcome = first;
    outcome.latency = latency;
  }
  outcome.points_without_grasp = std::move(given_up);
  return absl::OkStatus();
}

absl::StatusOr<GraspPointOutcome> GraspPipeline::Run(robot::Robot& robot,
                                                     const Matcher& matcher) const {
  if (!matcher) return absl::InvalidArgumentError("GraspPipeline::Run needs a matcher");
  using Clock = std::chrono::steady_clock;
  GraspPointOutcome outcome;
  DON_RETURN_IF_ERROR(Locate(robot, matcher, outcome));
  if (outcome.result != GraspPointResult::kMatchFound || !options_.execute) return outcome;

  // 4. Execute; on a failed hold, the next distinct feasible candidate (max_attempts), of the
  // same plan or, with retry_rescan, of a new search's plan.
  std::optional<GraspPlan> rescanned;  // the latest rescan's plan
  const GraspPlan* plan = &*outcome.plan;
  int scan = 0;
  for (int n = 0; n < options_.max_attempts; ++n) {
    GraspAttempt attempt;
    attempt.p_W = outcome.p_W;
    if (n > 0) {
      if (options_.retry_rescan) {
        const auto start = Clock::now();
        GraspPointOutcome again;
        DON_RETURN_IF_ERROR(Locate(robot, matcher, again));
        outcome.latency.rescan_s += SecondsSince(start);
        ++scan;
        ++outcome.rescans;
        if (again.result != GraspPointResult::kMatchFound) {
          outcome.retry_detail = absl::StrFormat("rescan %d: %s: %s", scan,
                                                 GraspPointResultName(again.result), again.detail);
          break;
        }
        rescanned = std::move(again.plan);
        plan = &*rescanned;
        attempt.p_W = again.p_W;
      }
      attempt.scan = scan;
      attempt.candidate = NextRetryCandidate(*plan, outcome.attempts, options_.retry_min_distance_m,
                                             options_.retry_min_angle_deg, scan);
      if (attempt.candidate < 0) {
        outcome.retry_detail = absl::StrFormat(
            "no feasible candidate of %s is at least %g mm or %g degrees from every pose tried",
            scan == 0 ? "the plan" : absl::StrFormat("rescan %d's plan", scan),
            options_.retry_min_distance_m * 1000, options_.retry_min_angle_deg);
        break;
      }
    }
    const GraspCandidate& candidate = n == 0 ? plan->best : plan->feasible[attempt.candidate];
    attempt.X_WG = candidate.X_WG;
    const auto start = Clock::now();
    auto executed =
        robot.ExecuteGrasp(attempt.X_WG, plan->approach_distance_m, candidate.opening_m);
    if (!executed.ok() &&
        (n == 0 || executed.status().code() != absl::StatusCode::kInvalidArgument)) {
      return executed.status();
    }
    if (executed.ok()) {
      attempt.grasp = *std::move(executed);
    } else {  // a retry's pose the robot refuses (out of reach): not held, try the next
      attempt.grasp.detail = absl::StrCat("not executed: ", executed.status().message());
    }
    attempt.execution_s = SecondsSince(start);
    outcome.latency.execution_s += attempt.execution_s;
    outcome.X_WG = attempt.X_WG;
    outcome.grasp = attempt.grasp;
    outcome.executed = true;
    outcome.attempts.push_back(std::move(attempt));
    if (outcome.grasp.held) break;
  }
  return outcome;
}

}  // namespace don::grasp
