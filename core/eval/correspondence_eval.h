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
//   the fraction of the object's pixels in B closer in descriptor space than the true match.
// Baselines in the same table: the centre of the object's mask in B, and the same pixel as in A.
// Reads ground_truth/: evaluation only, never training.

#include <filesystem>
#include <map>
#include <random>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "core/model/descriptor_model.h"

namespace don::eval {

struct EvalOptions {
  std::string object;          ///< object name; empty = the first object of scene A
  int pairs = 30;              ///< frame pairs, each from two different scenes when possible
  int queries_per_pair = 20;   ///< object pixels of A per pair
  double visibility_tolerance_m = 0.004;
  bool cross_scene = true;     ///< false: both frames from one scene (within-scene pairs)
  uint32_t seed = 1;
};

struct MethodResult {
  std::string method;
  std::vector<double> errors_px;          ///< one per query, full-resolution pixels
  std::vector<double> fraction_closer;    ///< models only: per query
  double Median() const;
  double Mean() const;
  double Pck(double k_px) const;
  double AucPck(double max_px = 100.0) const;  ///< mean of PCK@1..max_px
  double FractionBelowNormalized(double fraction_of_diagonal, double diagonal_px) const;
};

struct EvalReport {
  int pairs = 0, queries = 0;
  double image_diagonal_px = 800;
  std::vector<MethodResult> methods;  ///< models first, then the baselines
  std::string Table() const;          ///< human-readable table
  std::string Json() const;
  std::string ResultLine() const;     ///< "RESULT ..." with the headline figures
};

struct ModelUnderTest {
  std::string name;
  const model::DescriptorModel* model = nullptr;
  int image_width = 320;  ///< the resolution it runs at (height keeps the aspect ratio)
};

/// Evaluates `models` on ground-truth pairs drawn from `scenes` (collected by the simulator,
/// with ground_truth/). Every model sees the same pairs and queries.
absl::StatusOr<EvalReport> EvaluateCorrespondences(const std::vector<ModelUnderTest>& models,
                                                   const std::vector<std::filesystem::path>& scenes,
                                                   const EvalOptions& options);

}  // namespace don::eval
