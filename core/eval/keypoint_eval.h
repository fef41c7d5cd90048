#pragma once
// Cross-instance keypoint evaluation (class-general correspondence, the paper's consistent
// mode, §5.3): does the network map "the heel" of one shoe to "the heel" of ANOTHER shoe?
//
// Pairs: frame A from a scene showing instance X of a class, frame B from a scene showing a
// different instance Y of the same class (by library name; categories from world.yaml). For
// each keypoint name visible in both frames (core/sim/keypoint_projection.h: a depth test
// against the true depth), the query is X's keypoint pixel in A and the truth is Y's
// same-named keypoint pixel in B. A method answers with one pixel of B:
//   a model: the best match over all of B, û_b = argmin_u ||f(I_a)(u_a) - f(I_b)(u)|| (the
//            pixel-centre mapping between resolutions of core/eval/correspondence_eval.h);
//   baseline mask centre: the centroid of Y's pixels in B (the instance mask);
//   baseline same pixel: u_a itself.
// Metrics, in full-resolution pixels, per keypoint name and over all queries: median and mean
// error, PCK@10/20/40 px, and the fraction of answers off instance Y (background or another
// object). Each frame pair contributes one query per keypoint visible in both frames.
// Reads ground_truth/: evaluation only, never training. Thread-compatible.

#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "core/eval/correspondence_eval.h"
#include "core/eval/match_metrics.h"
#include "opencv2/core.hpp"

namespace don::eval {

struct KeypointEvalOptions {
  /// The class; empty = the category of the first object with keypoints in the first scene.
  std::string category;
  /// When not empty, frame B's instance must be one of these (e.g. unseen shoes) and frame A's
  /// must not (e.g. the training shoes): references on seen instances, targets on unseen ones.
  std::vector<std::string> target_objects;
  int pairs = 50;
  uint32_t seed = 1;
  double depth_tolerance_m = 0.01;  ///< visibility test (see keypoint_projection.h)
};

/// One keypoint query: reference pixel in A, true same-named keypoint pixel in B.
struct KeypointQuery {
  std::string keypoint;
  cv::Point2d a, b_true;
};

/// A keypoint visible in one frame: its name and full-resolution pixel (the image pixel that
/// passed the visibility test, see KeypointObservation::pixel).
struct VisibleKeypoint {
  std::string name;
  cv::Point2d uv;
};

/// The queries of one frame pair: every keypoint of A's instance (visible in A) whose
/// same-named keypoint of B's instance is visible in B, in A's order.
std::vector<KeypointQuery> CrossInstanceQueries(const std::vector<VisibleKeypoint>& visible_a,
                                                const std::vector<VisibleKeypoint>& visible_b);

/// One method's answers: per query, the error and whether it landed on the target instance.
struct KeypointMethodResult {
  std::string method;
  std::vector<std::string> keypoints;  ///< one per query
  std::vector<double> errors_px;       ///< one per query
  std::vector<bool> on_target;         ///< one per query

  void Add(const std::string& keypoint, double error_px, bool on_target_instance);
  /// The same summary metrics as MethodResult (median, mean, PCK) over the queries of one
  /// keypoint name, or over all queries when `keypoint` is empty.
  MethodResult Summary(const std::string& keypoint = "") const;
  double OffTargetFraction(const std::string& keypoint = "") const;
};

struct KeypointEvalReport {
  std::string category;
  int pairs = 0, queries = 0;
  std::vector<std::string> keypoint_names;  ///< sorted, those with at least one query
  std::map<std::string, int> pairs_by_objects;  ///< "sneakers->woman_shoes": pair count
  std::vector<KeypointMethodResult> methods;  ///< models, then mask centre, then same pixel
  std::vector<double> method_seconds;
  std::string Table() const;
  std::string Json() const;
  std::string ResultLine() const;  ///< "RESULT ..." with the overall figures per method
};

/// Scores one method's pixel for a query: adds the error and whether `found_b` lies on the
/// target instance of `instance_b` (CV_16UC1) to `result`.
void ScoreKeypointQuery(const KeypointQuery& query, const cv::Point2d& found_b,
                        const cv::Mat& instance_b, int target_instance,
                        KeypointMethodResult* result);

/// Evaluates `models` on cross-instance keypoint pairs drawn from `scenes` (collected by the
/// simulator). INVALID_ARGUMENT when the scenes hold fewer than two instances of the class (or
/// no target instance), FAILED_PRECONDITION when no pair with a keypoint visible in both frames
/// is found.
absl::StatusOr<KeypointEvalReport> EvaluateKeypoints(const std::vector<ModelUnderTest>& models,
                                                     const std::vector<std::filesystem::path>& scenes,
                                                     const KeypointEvalOptions& options);

}  // namespace don::eval
