#pragma once
// Correspondence evaluation against simulator ground truth (paper §5.1, with the simulator's
// exact surface coordinates instead of human labels).
//
// Ground-truth match: for a pixel u_a seeing the point s of the undeformed object surface
// (ground_truth/NNNNNN_surface_O.png), u_b* is the pixel of frame B, on the same object (by
// name, since instance ids differ between scenes), whose surface point is nearest to s; the
// query counts only when that nearest point is within `visibility_tolerance_m` (otherwise s is
// hidden in B).
//
// Metrics, with pixel errors in the scene's full image resolution (the paper's 640x480, image
// diagonal 800 px), whatever resolution the model runs at:
//   best-match error |û_b - u_b*|, û_b = argmin_u ||f(I_a)(u_a) - f(I_b)(u)|| over all pixels;
//   PCK@k (fraction with error <= k px), AUC of PCK over 1..100 px, mean / median error;
//   the CDF at 13% of the diagonal (the paper's headline threshold);
//   the fraction of the object's pixels in B closer in descriptor space than the true match;
//   the 3D error of the match in the object frame and where matches land (target object, another
//   object, background) — see core/eval/match_metrics.h.
// Baselines in the same table: dense SIFT / ORB (core/eval/dense_feature_baseline.h), the centre
// of the object's mask in B, and the same pixel as in A.
// Reads ground_truth/: evaluation only, never training.

#include <filesystem>
#include <map>
#include <random>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "core/eval/dense_feature_baseline.h"
#include "core/eval/match_metrics.h"
#include "core/model/descriptor_model.h"

namespace don::eval {

struct EvalOptions {
  std::string object;         ///< object name; empty = the first object of scene A
  int pairs = 30;             ///< frame pairs, each from two different scenes when possible
  int queries_per_pair = 20;  ///< object pixels of A per pair
  double visibility_tolerance_m = 0.004;
  bool cross_scene = true;  ///< false: both frames from one scene (within-scene pairs)
  uint32_t seed = 1;
  /// Hand-crafted baselines run on the full-resolution images (empty = none).
  std::vector<DenseFeatureOptions> feature_baselines;
  /// Figures kept in EvalReport::figures: a match-distance heatmap for the first query of each
  /// of the first `heatmap_queries` pairs, and descriptor images of frame A of the first
  /// `descriptor_frames` pairs (models only).
  int heatmap_queries = 0;
  int descriptor_frames = 0;
  /// Sub-pixel best-match search for the networks (the default; GraspPoint's matcher): the query
  /// descriptor bilinearly interpolated at the query's exact position, the best match found and
  /// refined by model::FindSubpixelMatch. false: the best descriptor pixel.
  bool subpixel = true;
  /// Reference descriptors averaged over up to this many views of scene A that see the query's
  /// point (model::MultiViewReferenceDescriptor, through A's rendered depth and camera poses;
  /// GraspPoint's references from stored frames do the same). 1: frame A's descriptor alone.
  /// Queries whose pixel has no rendered depth keep frame A's descriptor.
  int reference_views = 1;
};

struct Figure {
  std::string name;  ///< file name, e.g. "heatmap_00.png"
  cv::Mat bgr;       ///< CV_8UC3, BGR
};

struct EvalReport {
  int pairs = 0, queries = 0;
  double image_diagonal_px = 800;
  std::string object;
  std::vector<MethodResult> methods;   ///< models, then SIFT/ORB, then the trivial baselines
  std::vector<double> method_seconds;  ///< per method: descriptor + matching time
  std::vector<std::string> notes;      ///< how baselines were run (printed under the table)
  std::vector<Figure> figures;         ///< heatmaps and descriptor images (see EvalOptions)
  std::string Table() const;           ///< human-readable table
  std::string Json() const;
  std::string ResultLine() const;  ///< "RESULT ..." with the headline figures
};

struct ModelUnderTest {
  std::string name;
  const model::DescriptorModel* model = nullptr;
  int image_width = 320;  ///< the resolution it runs at (height keeps the aspect ratio)
};

/// One query of a descriptor network, given both descriptor images (CV_32FC(D)) computed at
/// `scale` = descriptor width / full image width. `query_a` and `true_b` are full-resolution
/// pixels; they map to descriptor pixels by the pixel-centre rule u_s = round((u + 0.5) * scale
/// - 0.5), and the best descriptor pixel maps back to full resolution by its centre,
/// u = (u_s + 0.5) / scale - 0.5. `mask_b` (CV_8UC1, the descriptor images' size) holds the
/// target object's pixels for the fraction closer in descriptor space than the true match.
/// With `subpixel`, the query descriptor is interpolated at the exact (sub-pixel) position of
/// query_a in the descriptor image and the found pixel is refined by model::RefineSubpixel
/// before mapping back. `reference` (optional) replaces the query descriptor taken from
/// descriptors_a (a multi-view reference, model/reference_views.h).
struct DescriptorQueryResult {
  cv::Point2d found_b;  ///< full-resolution pixel of B
  double fraction_closer = 0;
  cv::Mat distance_map;  ///< CV_32F at the descriptor resolution
};
absl::StatusOr<DescriptorQueryResult> MatchDescriptorImages(const cv::Mat& descriptors_a,
                                                            const cv::Mat& descriptors_b,
                                                            const cv::Mat& mask_b, double scale,
                                                            cv::Point query_a, cv::Point true_b,
                                                            bool subpixel = false,
                                                            const std::vector<float>* reference =
                                                                nullptr);

/// Evaluates `models` on ground-truth pairs drawn from `scenes` (collected by the simulator,
/// with ground_truth/). Every model sees the same pairs and queries.
absl::StatusOr<EvalReport> EvaluateCorrespondences(const std::vector<ModelUnderTest>& models,
                                                   const std::vector<std::filesystem::path>& scenes,
                                                   const EvalOptions& options);

/// Writes `cdf.png` (every method's CDF of normalised pixel error on one axis) and the report's
/// figures into `dir` (created if missing); returns the paths written.
absl::StatusOr<std::vector<std::filesystem::path>> WritePlots(const EvalReport& report,
                                                              const std::filesystem::path& dir);

}  // namespace don::eval
