#pragma once
// Multi-view voting for the target point: the 3D point that the views' match costs agree on,
// rather than each view's own best match.
//
// What it is for: each view's best match is decided by that view alone. When the reference
// pixel looks like another part of the object from some viewpoints (a shoe's heel collar and
// its toe on an unseen instance: git show 9a455f9:docs/results.md, "Scenarios ii and iii,
// sixth attempt"), two views can match the wrong part precisely while the views that see the
// right part match it less sharply, and triangulation then keeps the two that agree. Voting
// asks every view about every candidate instead:
//   candidates: each view's `candidates_per_view` lowest local minima of its cost map (at least
//     `candidate_separation_px` apart, cost <= threshold), lifted to 3D by DepthAtMatch;
//   a candidate p_W is scored by every view j that sees it: project p_W into j; j does not vote
//     when p_W is outside its image, behind it, or hidden (j's depth there, DepthAtMatch, is more
//     than `occlusion_margin_m` nearer than p_W); otherwise j's cost c_j is the lowest cost
//     within `search_radius_px` of the projection, and j's vote is max(0, threshold - c_j);
//   a view also does not vote when the candidate's surface faces away from it (skip_back_faces);
//   score = the mean vote over the views that see it (at least 2; mean_score), or their sum. A
//     point several views find fairly good outscores one that two views find very good and the
//     others find bad.
// The result is the best-scoring candidate, how many views support it (their own best match
// lies near its projection), and for each view that votes for it the pixel to triangulate: the
// view's own best match if it lies within search_radius_px of the projection (it is sub-pixel),
// else the lowest-cost cell there.
//
// Cost maps: CV_32FC1, lower is better, +infinity where not searched; cell centres map to
// full-resolution pixels as u = (x + 0.5) / scale - 0.5 (PixelMatch::cost_map_scale).
// Frames and units as in depth_at_match.h. Thread-safe: a pure function.

#include <optional>
#include <vector>

#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "core/geometry/camera.h"
#include "core/geometry/rigid_transform.h"
#include "core/grasp/depth_at_match.h"
#include "opencv2/core.hpp"

namespace don::grasp {

struct MultiViewVoteOptions {
  /// true (default): vote where the matcher gives cost maps. false: each view's own best match.
  /// Measured against false in docs/results.md, "Scenarios ii and iii" (the defaults' table):
  /// it helps on the unseen shoes' heel collar and is neutral on the sneaker's tongue in
  /// clutter. On two sets of toy-train trials: unchanged (60/60, and 60/60 no match with it
  /// absent), beside the toy car 54 -> 53 of 60 (git show 9a455f9:docs/results.md, "Scenarios
  /// ii and iii, sixth attempt").
  bool enabled = true;
  int candidates_per_view = 5;             ///< > 0
  double candidate_separation_px = 24.0;   ///< full-resolution pixels, >= 0
  double search_radius_px = 12.0;          ///< full-resolution pixels, >= 0
  double occlusion_margin_m = 0.02;        ///< >= 0
  /// A view supports a candidate when the view sees it and its own best match (lowest cost
  /// minimum under the threshold) lies within this many pixels of its projection. Votes are no
  /// evidence that the target is there at all (with the target absent, some cell near any
  /// candidate's projection is usually under the threshold); support is, as the views' own
  /// agreement is in GraspPipeline.
  double support_radius_px = 24.0;  ///< >= 0
  /// A view does not vote for a candidate whose surface faces away from it: it sees the other
  /// side of a thin wall (a shoe's heel collar from the front, its inside), which is not what
  /// the reference showed. The normal is the source view's depth, normal_offset_px to each
  /// side of the candidate; a candidate without one is judged by every view.
  bool skip_back_faces = true;
  double normal_offset_px = 4.0;  ///< > 0
  /// true: the score is the sum of votes over max(2, the views that see the candidate), so a
  /// part that some views see badly is not outvoted by one that every view sees fairly well.
  /// false: the sum of votes.
  bool mean_score = true;
};

/// One view as the vote sees it.
struct VoteView {
  geometry::RigidTransform X_WC = geometry::RigidTransform::Identity();
  cv::Mat depth_mm;  ///< CV_16UC1, the camera's size
  cv::Mat cost_map;  ///< CV_32FC1; empty: the view was not searched (votes for nothing)
  double cost_map_scale = 1.0;  ///< cost-map width / image width (> 0)
  std::optional<Eigen::Vector2d> best_uv;  ///< the matcher's best match, full resolution
};

struct VoteCandidate {
  Eigen::Vector3d p_W = Eigen::Vector3d::Zero();
  /// Its surface normal from the source view's depth, towards that camera (absent: no depth
  /// around it); skip_back_faces judges the other views by it.
  std::optional<Eigen::Vector3d> normal_W;
  int source_view = -1;  ///< the view whose cost minimum it is
  double score = 0;
  int voting_views = 0;
  int supporting_views = 0;
};

struct MultiViewVote {
  VoteCandidate best;
  int candidates = 0;  ///< how many were scored
  /// Per view: the pixel to triangulate for `best` (absent: the view does not vote for it), and
  /// its cost (+infinity when absent).
  std::vector<std::optional<Eigen::Vector2d>> uv;
  std::vector<double> cost;
};

/// INVALID_ARGUMENT: bad options, threshold <= 0, a cost map of the wrong type, a depth image of
/// the wrong type or size, exclusion_radius_m < 0. NOT_FOUND: no view has a cost minimum under
/// the threshold with depth, or every such candidate lies within exclusion_radius_m of a point
/// of `excluded_W` (points already tried: GraspPipelineOptions::alternative_points).
absl::StatusOr<MultiViewVote> VoteForPoint(const std::vector<VoteView>& views,
                                           const geometry::PinholeCamera& camera,
                                           double threshold,
                                           const DepthAtMatchOptions& depth_options,
                                           const MultiViewVoteOptions& options,
                                           const std::vector<Eigen::Vector3d>& excluded_W = {},
                                           double exclusion_radius_m = 0);

}  // namespace don::grasp
