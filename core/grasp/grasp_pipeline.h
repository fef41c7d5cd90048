#pragma once
// GraspPoint: find the user's target point in new views and grasp it (paper Sec. 5.4,
// appendix C), with multi-view triangulation instead of the paper's single view.
//
// What it is for: it ties the grasp module's pieces together on a Robot:
//   for each viewpoint X_WC: move the camera, capture RGBD, ask the matcher for the best match
//     (pixel, descriptor distance); a match counts when distance <= match_threshold; its depth is
//     read by DepthAtMatch;
//   triangulate the accepted matches (Triangulate) -> p_W;
//   fuse all captured frames into a cloud (FusePointCloud) and plan a grasp at p_W (PlanGrasp);
//   execute it (Robot::ExecuteGrasp) and report; optionally retry other candidates of the plan,
//   or of a new search's plan (retry_rescan), when the robot reports that the grasp did not
//   hold (max_attempts).
// The matcher is any function from an RGB image to its best match, so this file knows nothing
// of descriptor networks: production passes DescriptorModel + FindBestMatch, tests may pass a
// simulator ground-truth lookup.
//
// Viewpoints: the matches need views that see the target, and the grasp needs both contact
// surfaces in the cloud, so include a view of the object's far side (it need not match; all
// captured frames are fused).
//
// Frames and units: W world, C camera (OpenCV), G gripper (core/robot/robot.h). Metres,
// seconds; match distances in the matcher's units.
// Thread-safety: a GraspPipeline is immutable; Run() drives the robot, so one Run() at a time
// per robot. Stage latencies use the steady clock (reporting only, no behaviour depends on it).

#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "core/geometry/rigid_transform.h"
#include "core/grasp/depth_at_match.h"
#include "core/grasp/grasp_planner.h"
#include "core/grasp/multi_view_vote.h"
#include "core/grasp/point_cloud.h"
#include "core/grasp/triangulation.h"
#include "core/robot/robot.h"
#include "opencv2/core.hpp"

namespace don::grasp {

/// The best match of the reference in one image.
struct PixelMatch {
  Eigen::Vector2d uv = Eigen::Vector2d::Zero();  ///< pixel (u right, v down)
  double distance = 0;                           ///< descriptor distance (lower is better)
  /// Seconds the matcher spent computing the image's descriptors (the network's forward pass),
  /// reported as the inference stage; the rest of the matcher's time counts as matching.
  double inference_s = 0;
  /// Optional, for multi-view voting (multi_view_vote.h): the matcher's cost (descriptor
  /// distance) on its own grid, CV_32FC1, +infinity where not searched; cell centres map to
  /// full-resolution pixels as u = (x + 0.5) / cost_map_scale - 0.5. Empty: the view does not
  /// take part in voting.
  cv::Mat cost_map;
  double cost_map_scale = 1.0;
};

/// Maps an RGB image (CV_8UC3, RGB order) to its best match among the pixels where
/// `search_mask` (CV_8UC1, the image's size) is nonzero; an empty mask means every pixel. An
/// error aborts Run(), and so does a pixel outside the image (INVALID_ARGUMENT).
using Matcher =
    std::function<absl::StatusOr<PixelMatch>(const cv::Mat& rgb, const cv::Mat& search_mask)>;

/// A second look (off by default): once the point is located, the camera moves to distance_m
/// from it, looking straight at it from the side the agreeing views saw it from (raised to at
/// least min_elevation_deg above the table), and the match is searched again within
/// search_radius_m of the point. The close view sees the point larger and centred; its match's
/// depth point lies on the surface, where a triangulated point may float beside it.
/// Measured on against off in docs/results.md, "Scenarios ii and iii" (the defaults' table).
/// When it was added, on a class-general point on unseen shoes it cut the median error from 12
/// to 10 mm and added 7 of 150 grasps; on a specific instance in clutter it changed nothing; on
/// a point the search views already locate within 3 mm it doubled the error (git show
/// 9a455f9:docs/results.md, "Scenarios ii and iii, seventh attempt"). The views' own matches
/// still decide whether the target is there: this only moves a located point.
struct LookCloserOptions {
  bool enabled = false;
  double distance_m = 0.40;  ///< the sensor's depth starts at about 0.35 m
  double search_radius_m = 0.02;
  double min_elevation_deg = 35.0;
  /// kReplace: the close view's depth point becomes the located point; kMean: the mean of the
  /// two; kLocateOnly: report it (LookCloserView) without moving the point.
  enum class Mode { kReplace, kMean, kLocateOnly } mode = Mode::kReplace;
  /// The close view's point is used only when it lies within this of the located point: a
  /// farther one is usually a ray past an edge (a collar's rim, into the shoe).
  double max_move_m = 0.012;
  /// Fuse the close view into the grasp planner's cloud (measured worse: off; git show
  /// 9a455f9:docs/results.md, "Scenarios ii and iii, seventh attempt").
  bool fuse = false;
};

struct GraspPipelineOptions {
  /// Camera poses to visit, in order (at least one).
  std::vector<geometry::RigidTransform> viewpoints_X_WC;
  /// A view's match counts when its distance is <= this (calibrated per model; > 0).
  double match_threshold = 0;
  /// The target counts as found only when at least this many views' matches agree on one 3D
  /// point (triangulation inliers; capped at the number of viewpoints). A lone match under the
  /// threshold is more often another object that looks alike than the target seen once, so the
  /// default of 2 turns those into NO_MATCH when the target is absent.
  int min_agreeing_views = 2;
  /// > 0: the target is on an object, so each view's match is searched only among pixels whose
  /// depth puts them at least this far above the table (z_W = planner.table_height_m, the plane
  /// the planner assumes), after a 3x3 opening against depth noise; a view with fewer than
  /// `min_search_pixels` such pixels has no match (nothing stands on the table there).
  /// <= 0 (default): search every pixel, as the paper does. Measured on shoes (git show
  /// 9a455f9:docs/results.md, "Scenarios ii and iii, second attempt"), 6 mm moved matches from
  /// the table onto the shoes but also onto the distractors, so "no match" with the target
  /// absent got rarer; hence off by default.
  double search_min_height_m = 0.0;
  int min_search_pixels = 50;
  DepthAtMatchOptions depth;
  /// enabled (default): the pixels triangulated are the ones the views' cost maps agree on
  /// (VoteForPoint) instead of each view's own best match; needs the matcher's cost maps (a
  /// matcher without them gets each view's own best match).
  MultiViewVoteOptions vote;
  /// With voting, when no grasp is feasible at the located point (NO_GRASP): vote again without
  /// the candidates within alternative_exclusion_m of the points tried so far, and plan at the
  /// new winner when at least min_agreeing_views views support it (their own best matches lie
  /// near it, as VoteForPoint counts support) and its pixels triangulate; up to this many more
  /// points. The next-best point the views agree on, tried only where the best one cannot be
  /// grasped: on an unseen shoe a quarter of scenario ii's trials located the toe instead of
  /// the heel collar, where no grasp fits. Measured over 300 trials each (docs/results.md,
  /// "Scenarios ii and iii"): (ii) 165 -> 185 successes (86 -> 102 within 10 mm), (iii) 142 ->
  /// 145, the same 2 grasps of another shoe; 3 points gave (ii) the same as 1.
  /// GraspPointOutcome::points_without_grasp lists the points given up. 0: off. In [0, 8].
  int alternative_points = 1;
  double alternative_exclusion_m = 0.03;
  TriangulationOptions triangulation;
  LookCloserOptions look_closer;
  PointCloudOptions cloud;
  /// true (default): the cloud fused for the planner keeps only the points it can use, within
  /// PlannerCloudRadius of the located point (plus a voxel's diagonal) and above the table
  /// crop (less a voxel), so that every voxel it uses is whole. The plan is that of the full
  /// cloud (up to the order of each voxel's float sum); fusion is several times faster.
  bool crop_cloud_to_planner = true;
  GraspPlannerOptions planner;
  /// false: plan only (no ExecuteGrasp).
  bool execute = true;
  /// Retry on a failed hold (off by default: 1). When the robot reports that an executed grasp
  /// did not hold (GraspOutcome::held false: a slip, nothing between the fingers, a collision
  /// on the approach), the next feasible candidate of the same plan, best first, is executed,
  /// up to this many executions in all. A candidate is skipped when its gripper pose is within
  /// both retry_min_distance_m (translation) and retry_min_angle_deg (rotation) of a pose
  /// already tried: a pose that close usually fails the same way. A grasp that holds is never
  /// retried, even when it holds the wrong point or object: the robot cannot tell.
  /// Without retry_rescan, the retry assumes the failed attempt left the object where the
  /// views saw it (true of the simulator, which does not push objects); on a real robot, where
  /// a slipping finger can push or tip the object, set retry_rescan. A retry's pose that the
  /// robot refuses (INVALID_ARGUMENT, e.g. out of reach) counts as an attempt that did not hold.
  /// In [1, 20].
  int max_attempts = 1;
  double retry_min_distance_m = 0.005;
  double retry_min_angle_deg = 20.0;
  /// true: before each retry the robot searches again (the viewpoints, the match, the 3D point
  /// and a new plan, as for the first attempt), and the retry executes the new plan's best
  /// candidate that is distinct (as above) from the poses tried. It follows an object the
  /// failed grasp moved, at the cost of a search per retry (GraspPointLatency::rescan_s).
  /// Retrying stops when the rescan finds no match or no grasp (GraspPointOutcome::retry_detail).
  bool retry_rescan = false;
};

enum class GraspPointResult {
  kMatchFound,    ///< located and planned (and executed unless execute = false): see `grasp`
  kNoMatch,       ///< no view had a match under the threshold
  kDepthInvalid,  ///< matches, but no 3D point (no depth and too few views to triangulate)
  kNoGrasp,       ///< a point, but no feasible grasp around it
};
const char* GraspPointResultName(GraspPointResult result);

/// One visited view.
struct ViewMatch {
  geometry::RigidTransform X_WC = geometry::RigidTransform::Identity();
  PixelMatch match;
  bool accepted = false;                     ///< distance <= threshold
  /// Pixels the match was searched among (the whole image without search_min_height_m); 0: too
  /// few above the table, not searched (match.distance is then +infinity).
  int search_pixels = 0;
  std::optional<Eigen::Vector3d> p_W_depth;  ///< from DepthAtMatch, when accepted and valid
  std::string depth_detail;                  ///< why depth was invalid, if it was
  /// With voting: the pixel triangulated for this view (absent: the view did not vote for the
  /// winning point); p_W_depth and depth_detail are then that pixel's.
  std::optional<Eigen::Vector2d> voted_uv;
  /// Index of this view's observation in the triangulation input (TriangulatedPoint's per-view
  /// vectors), -1 when it had none.
  int observation = -1;
};

/// Seconds per stage.
struct GraspPointLatency {
  double capture_s = 0;   ///< moves and captures
  double inference_s = 0;  ///< descriptors of the captured images (PixelMatch::inference_s)
  double matching_s = 0;   ///< the rest of the matcher (best match) and depth lookup
  double triangulation_s = 0;
  double planning_s = 0;  ///< cloud fusion + grasp planning
  double execution_s = 0;  ///< all attempts
  double rescan_s = 0;  ///< the retries' searches, in all (retry_rescan); not in the above
};

/// One executed grasp (GraspPipelineOptions::max_attempts).
struct GraspAttempt {
  /// The plan the candidate came from: 0 the first search's (GraspPointOutcome::plan), n the
  /// n-th rescan's (retry_rescan).
  int scan = 0;
  int candidate = 0;  ///< index into that plan's feasible candidates (0: its best)
  Eigen::Vector3d p_W = Eigen::Vector3d::Zero();  ///< the located point that plan was made for
  geometry::RigidTransform X_WG = geometry::RigidTransform::Identity();
  robot::GraspOutcome grasp;
  double execution_s = 0;
};

/// What the second look saw (LookCloserOptions).
struct LookCloserView {
  geometry::RigidTransform X_WC = geometry::RigidTransform::Identity();  ///< as captured
  PixelMatch match;  ///< in the close view, within its search disk
  std::optional<Eigen::Vector3d> p_W_depth;  ///< DepthAtMatch at the match, when valid
  bool used = false;                         ///< it moved the located point
  Eigen::Vector3d p_W_before = Eigen::Vector3d::Zero();  ///< the located point before it
  /// Why it was not used, if it was not (out of reach, no depth, too far from the point).
  std::string detail;
};

struct GraspPointOutcome {
  GraspPointResult result = GraspPointResult::kNoMatch;
  std::string detail;  ///< human-readable reason for anything but kMatchFound
  std::vector<ViewMatch> views;
  std::optional<TriangulatedPoint> point;
  std::optional<MultiViewVote> vote;  ///< with voting, when any view had a candidate
  std::optional<LookCloserView> closer;  ///< with look_closer, once a point was located
  /// GraspPipelineOptions::alternative_points: the located points where no grasp was feasible,
  /// in order, each with the planner's reason; p_W is then the point planned last (or, when
  /// every point failed, the first, and the result NO_GRASP with the first point's detail).
  struct PointWithoutGrasp {
    Eigen::Vector3d p_W = Eigen::Vector3d::Zero();
    std::string detail;
  };
  std::vector<PointWithoutGrasp> points_without_grasp;
  Eigen::Vector3d p_W = Eigen::Vector3d::Zero();  ///< the located point (point->p_W)
  /// The fused cloud of all views (W, metres) the grasp was planned on (with
  /// crop_cloud_to_planner, only its part near the point); empty when no point was located.
  /// For display and debugging.
  std::vector<Eigen::Vector3f> cloud_W;
  std::optional<GraspPlan> plan;
  /// The grasp: the plan's best, or when executed, the last attempt's pose (the one that held,
  /// if any did).
  geometry::RigidTransform X_WG = geometry::RigidTransform::Identity();
  bool executed = false;
  robot::GraspOutcome grasp;  ///< what the robot reported for X_WG (when executed)
  /// Every executed grasp in order (one unless max_attempts > 1 and the first failed to hold).
  std::vector<GraspAttempt> attempts;
  int rescans = 0;  ///< the searches the retries made (retry_rescan)
  /// Why retrying stopped before a grasp held and before max_attempts (empty otherwise).
  std::string retry_detail;
  GraspPointLatency latency;
};

/// CV_8UC1, depth_mm's size: 255 where the pixel's depth (CV_16UC1, mm, 0 = none) puts its
/// point at z_W >= min_z_W, after a 3x3 opening; all 0 for another depth type.
cv::Mat AboveTableMask(const cv::Mat& depth_mm, const geometry::PinholeCamera& camera,
                       const geometry::RigidTransform& X_WC, double min_z_W);

/// The retry's choice (GraspPipelineOptions::max_attempts): the index of the first of
/// plan.feasible that was not tried (an attempt of the same `scan` with that index) and whose
/// pose is, from every tried pose, at least min_distance_m away or at least min_angle_deg
/// rotated; -1 when there is none. `plan` is the plan of search `scan` (GraspAttempt::scan).
int NextRetryCandidate(const GraspPlan& plan, const std::vector<GraspAttempt>& attempts,
                       double min_distance_m, double min_angle_deg, int scan = 0);

/// The most views GraspPipelineOptions::min_agreeing_views may ask for.
inline constexpr int kMaxAgreeingViews = 16;

/// The one range check of the options every front end shares: OK, or INVALID_ARGUMENT naming
/// the field as it is spelled here ("look_closer.distance_m is 5; it must be in [0.15, 2]"):
/// no viewpoints or a non-finite one, match_threshold <= 0, a planner.contact_depths_m entry
/// outside [0, 0.045), and every range of core/grasp/pipeline_option_table.h.
absl::Status ValidateGraspPipelineOptions(const GraspPipelineOptions& options);

class GraspPipeline {
 public:
  /// INVALID_ARGUMENT as ValidateGraspPipelineOptions.
  static absl::StatusOr<GraspPipeline> Create(const GraspPipelineOptions& options);

  /// Runs one GraspPoint. Robot, matcher and internal errors are returned as a status; the
  /// outcomes above (no match, no grasp, ...) are values.
  absl::StatusOr<GraspPointOutcome> Run(robot::Robot& robot, const Matcher& matcher) const;

  const GraspPipelineOptions& options() const { return options_; }

 private:
  explicit GraspPipeline(const GraspPipelineOptions& options) : options_(options) {}
  /// Steps 1-3 (search, 3D point, plan) into `outcome`, whose result says how far they got;
  /// adds to its latency.
  absl::Status Locate(robot::Robot& robot, const Matcher& matcher,
                      GraspPointOutcome& outcome) const;
  GraspPipelineOptions options_;
};

}  // namespace don::grasp
