#include "core/training/canonical_frame.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "Eigen/Eigenvalues"
#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"

namespace don::training {
namespace {

// Mean distance from each point of `from` to its nearest point of `to`.
double MeanNearest(const std::vector<Eigen::Vector3d>& from,
                   const std::vector<Eigen::Vector3d>& to) {
  double sum = 0;
  for (const Eigen::Vector3d& p : from) {
    double best = std::numeric_limits<double>::infinity();
    for (const Eigen::Vector3d& q : to) best = std::min(best, (p - q).squaredNorm());
    sum += std::sqrt(best);
  }
  return sum / from.size();
}

std::vector<Eigen::Vector3d> NormalizeAll(const CanonicalFrame& frame,
                                          const std::vector<Eigen::Vector3d>& points_W) {
  std::vector<Eigen::Vector3d> q;
  q.reserve(points_W.size());
  for (const Eigen::Vector3d& p : points_W) q.push_back(frame.Normalize(p));
  return q;
}

// Calls visit(flat index, p_W) for every `stride`-th row and column's object pixel with depth.
template <typename Visit>
void ForEachObjectPoint(const FrameGeometry& frame, int stride, Visit visit) {
  const bool masked = !frame.mask.empty();
  for (int v = 0; v < frame.depth_mm.rows; v += stride) {
    const uint16_t* depth = frame.depth_mm.ptr<uint16_t>(v);
    const uint8_t* mask = masked ? frame.mask.ptr<uint8_t>(v) : nullptr;
    for (int u = 0; u < frame.depth_mm.cols; u += stride) {
      if (depth[u] == 0 || (masked && !mask[u])) continue;
      visit(v * frame.depth_mm.cols + u,
            frame.X_WC * frame.camera.BackProject(Eigen::Vector2d(u, v), depth[u] * 1e-3));
    }
  }
}

}  // namespace

absl::StatusOr<std::vector<Eigen::Vector3d>> ObjectPointsW(const FrameGeometry& frame, int stride) {
  DON_RETURN_IF_ERROR(ValidateFrameGeometry(frame, "frame"));
  if (stride < 1) return absl::InvalidArgumentError(absl::StrCat("stride ", stride, " < 1"));
  std::vector<Eigen::Vector3d> points;
  ForEachObjectPoint(frame, stride,
                     [&](int32_t, const Eigen::Vector3d& p_W) { points.push_back(p_W); });
  return points;
}

absl::StatusOr<CanonicalFrame> EstimateCanonicalFrame(
    const std::vector<Eigen::Vector3d>& points_W) {
  if (points_W.size() < 10) {
    return absl::InvalidArgumentError(
        absl::StrCat("a canonical frame needs at least 10 object points, got ", points_W.size()));
  }
  Eigen::Vector2d mean = Eigen::Vector2d::Zero();
  for (const Eigen::Vector3d& p : points_W) {
    if (!p.allFinite()) return absl::InvalidArgumentError("a canonical frame point is not finite");
    mean += p.head<2>();
  }
  mean /= points_W.size();
  Eigen::Matrix2d covariance = Eigen::Matrix2d::Zero();
  for (const Eigen::Vector3d& p : points_W) {
    const Eigen::Vector2d d = p.head<2>() - mean;
    covariance += d * d.transpose();
  }
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> solver(covariance);
  const Eigen::Vector2d major = solver.eigenvectors().col(1);  // eigenvalues ascend
  CanonicalFrame frame;
  frame.R_KW.row(0) = Eigen::Vector3d(major.x(), major.y(), 0);
  frame.R_KW.row(2) = Eigen::Vector3d::UnitZ();
  frame.R_KW.row(1) = frame.R_KW.row(2).cross(frame.R_KW.row(0));
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity());
  Eigen::Vector3d hi = -lo;
  for (const Eigen::Vector3d& p : points_W) {
    const Eigen::Vector3d k = frame.R_KW * p;
    lo = lo.cwiseMin(k);
    hi = hi.cwiseMax(k);
  }
  const Eigen::Vector3d bottom_centre_K(0.5 * (lo.x() + hi.x()), 0.5 * (lo.y() + hi.y()), lo.z());
  frame.origin_W = frame.R_KW.transpose() * bottom_centre_K;
  frame.extent = (hi - lo).cwiseMax(1e-3);
  return frame;
}

double NormalizedChamferDistance(const CanonicalFrame& frame_a,
                                 const std::vector<Eigen::Vector3d>& points_a_W,
                                 const CanonicalFrame& frame_b,
                                 const std::vector<Eigen::Vector3d>& points_b_W) {
  if (points_a_W.empty() || points_b_W.empty()) return std::numeric_limits<double>::infinity();
  const std::vector<Eigen::Vector3d> a = NormalizeAll(frame_a, points_a_W);
  const std::vector<Eigen::Vector3d> b = NormalizeAll(frame_b, points_b_W);
  return 0.5 * (MeanNearest(a, b) + MeanNearest(b, a));
}

CanonicalFrame AlignCanonicalFrame(const CanonicalFrame& frame,
                                   const std::vector<Eigen::Vector3d>& points_W,
                                   const CanonicalFrame& reference,
                                   const std::vector<Eigen::Vector3d>& reference_points_W,
                                   double* chamfer) {
  CanonicalFrame best = frame;
  double best_distance = std::numeric_limits<double>::infinity();
  if (points_W.empty() || reference_points_W.empty()) {
    if (chamfer != nullptr) *chamfer = best_distance;
    return best;
  }
  const std::vector<Eigen::Vector3d> q = NormalizeAll(frame, points_W);
  const std::vector<Eigen::Vector3d> q_reference = NormalizeAll(reference, reference_points_W);
  for (const double sx : {1.0, -1.0}) {
    for (const double sy : {1.0, -1.0}) {
      // The box is centred on the origin in x and y, so flipping an axis keeps origin and
      // extent and negates that normalised coordinate.
      const Eigen::Vector3d flip(sx, sy, 1.0);
      std::vector<Eigen::Vector3d> flipped = q;
      for (Eigen::Vector3d& p : flipped) p = p.cwiseProduct(flip);
      const double distance =
          0.5 * (MeanNearest(flipped, q_reference) + MeanNearest(q_reference, flipped));
      if (distance < best_distance) {
        best_distance = distance;
        best = frame;
        best.R_KW.row(0) *= sx;
        best.R_KW.row(1) *= sy;
      }
    }
  }
  if (chamfer != nullptr) *chamfer = best_distance;
  return best;
}

absl::StatusOr<Correspondences> FindCanonicalCorrespondences(
    const FrameGeometry& a, const CanonicalFrame& frame_a, const FrameGeometry& b,
    const CanonicalFrame& frame_b, int max_samples, double max_distance, std::mt19937* rng) {
  DON_RETURN_IF_ERROR(ValidateFrameGeometry(a, "frame A"));
  DON_RETURN_IF_ERROR(ValidateFrameGeometry(b, "frame B"));
  if (max_samples < 1 || !(max_distance > 0)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "max_samples (", max_samples, ") must be >= 1 and max_distance (", max_distance, ") > 0"));
  }
  std::vector<int32_t> flat_a, flat_b;
  std::vector<Eigen::Vector3d> q_a, q_b;
  ForEachObjectPoint(a, 1, [&](int32_t flat, const Eigen::Vector3d& p_W) {
    flat_a.push_back(flat);
    q_a.push_back(frame_a.Normalize(p_W));
  });
  ForEachObjectPoint(b, 1, [&](int32_t flat, const Eigen::Vector3d& p_W) {
    flat_b.push_back(flat);
    q_b.push_back(frame_b.Normalize(p_W));
  });
  Correspondences result;
  if (q_a.empty() || q_b.empty()) return result;
  std::vector<size_t> order(q_a.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::shuffle(order.begin(), order.end(), *rng);
  order.resize(std::min(order.size(), static_cast<size_t>(max_samples)));
  const double max_squared = max_distance * max_distance;
  for (const size_t i : order) {
    double best = max_squared;
    int found = -1;
    for (size_t j = 0; j < q_b.size(); ++j) {
      const double d = (q_a[i] - q_b[j]).squaredNorm();
      if (d <= best) {
        best = d;
        found = static_cast<int>(j);
      }
    }
    if (found < 0) continue;
    result.flat_a.push_back(flat_a[i]);
    result.flat_b.push_back(flat_b[found]);
  }
  return result;
}

absl::StatusOr<SceneCanonicalFrames> ComputeSceneCanonicalFrames(const TrainingDataset& dataset,
                                                                 int frames_per_scene,
                                                                 int max_points, uint32_t seed) {
  std::mt19937 rng(seed);
  std::vector<std::vector<Eigen::Vector3d>> points(dataset.num_scenes());
  SceneCanonicalFrames result;
  for (int s = 0; s < dataset.num_scenes(); ++s) {
    const std::vector<int>& frames = dataset.frames(s);
    const int count = std::min<int>(frames_per_scene, frames.size());
    for (int k = 0; k < count; ++k) {
      const int index = frames[static_cast<size_t>(k) * frames.size() / count];
      DON_ASSIGN_OR_RETURN(auto frame, dataset.Load(s, index));
      DON_ASSIGN_OR_RETURN(std::vector<Eigen::Vector3d> seen, ObjectPointsW(frame->geometry, 2));
      points[s].insert(points[s].end(), seen.begin(), seen.end());
    }
    std::shuffle(points[s].begin(), points[s].end(), rng);
    if (static_cast<int>(points[s].size()) > max_points) points[s].resize(max_points);
    absl::StatusOr<CanonicalFrame> frame = EstimateCanonicalFrame(points[s]);
    if (!frame.ok()) {
      return absl::FailedPreconditionError(
          absl::StrCat("scene ", dataset.scene(s).scene_dir().string(),
                       ": no canonical object frame: ", frame.status().message()));
    }
    result.frames.push_back(*frame);
    result.points.push_back(static_cast<int>(points[s].size()));
  }
  for (int s = 0; s < dataset.num_scenes(); ++s) {
    double chamfer = 0;
    if (s > 0) {
      result.frames[s] =
          AlignCanonicalFrame(result.frames[s], points[s], result.frames[0], points[0], &chamfer);
    }
    result.chamfer.push_back(chamfer);
  }
  return result;
}

}  // namespace don::training
