#include "core/training/correspondence_finder.h"

#include <algorithm>
#include <cmath>
#include <numeric>

#include "absl/strings/str_format.h"
#include "core/common/status_macros.h"

namespace don::training {

absl::Status ValidateFrameGeometry(const FrameGeometry& frame, const char* name) {
  if (frame.depth_mm.empty() || frame.depth_mm.type() != CV_16UC1) {
    return absl::InvalidArgumentError(
        absl::StrFormat("frame %s: rendered depth must be CV_16UC1 in mm", name));
  }
  if (frame.depth_mm.cols != frame.camera.width() || frame.depth_mm.rows != frame.camera.height()) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "frame %s: depth is %dx%d but the camera is %dx%d", name, frame.depth_mm.cols,
        frame.depth_mm.rows, frame.camera.width(), frame.camera.height()));
  }
  if (!frame.mask.empty() &&
      (frame.mask.type() != CV_8UC1 || frame.mask.size() != frame.depth_mm.size())) {
    return absl::InvalidArgumentError(
        absl::StrFormat("frame %s: mask must be CV_8UC1 of the depth's size", name));
  }
  return absl::OkStatus();
}

absl::StatusOr<Correspondences> FindCorrespondences(const FrameGeometry& a,
                                                    const FrameGeometry& b,
                                                    const CorrespondenceOptions& options,
                                                    std::mt19937* rng) {
  DON_RETURN_IF_ERROR(ValidateFrameGeometry(a, "A"));
  DON_RETURN_IF_ERROR(ValidateFrameGeometry(b, "B"));
  const int width_a = a.camera.width(), height_a = a.camera.height();
  const int width_b = b.camera.width(), height_b = b.camera.height();

  // Candidate pixels of A: valid depth (and on the mask).
  std::vector<int32_t> candidates;
  candidates.reserve(static_cast<size_t>(width_a) * height_a / 4);
  const bool use_mask = options.sample_on_mask && !a.mask.empty();
  for (int v = 0; v < height_a; ++v) {
    const uint16_t* depth = a.depth_mm.ptr<uint16_t>(v);
    const uint8_t* mask = use_mask ? a.mask.ptr<uint8_t>(v) : nullptr;
    for (int u = 0; u < width_a; ++u) {
      if (depth[u] != 0 && (!mask || mask[u] != 0)) candidates.push_back(v * width_a + u);
    }
  }
  // Partial Fisher-Yates: the first n entries become a uniform sample without replacement.
  const size_t n = std::min<size_t>(candidates.size(), std::max(0, options.max_samples));
  for (size_t i = 0; i < n; ++i) {
    std::uniform_int_distribution<size_t> pick(i, candidates.size() - 1);
    std::swap(candidates[i], candidates[pick(*rng)]);
  }

  // Relative pose and pinhole terms, hoisted out of the loop.
  const Eigen::Isometry3d X_CbCa = b.X_WC.inverse() * a.X_WC;
  const Eigen::Matrix3d R = X_CbCa.linear();
  const Eigen::Vector3d t = X_CbCa.translation();
  const bool undistorted_a = a.camera.distortion().IsZero();
  const bool undistorted_b = b.camera.distortion().IsZero();
  const double tolerance_mm = options.occlusion_tolerance_m * 1000.0;
  const double gap_mm = options.max_depth_gap_m * 1000.0;

  Correspondences result;
  result.flat_a.reserve(n);
  result.flat_b.reserve(n);
  for (size_t i = 0; i < n; ++i) {
    const int32_t flat = candidates[i];
    const int u = flat % width_a, v = flat / width_a;
    const double z_a = a.depth_mm.at<uint16_t>(v, u) * 1e-3;
    Eigen::Vector3d p_Ca;
    if (undistorted_a) {
      p_Ca = Eigen::Vector3d((u - a.camera.cx()) / a.camera.fx() * z_a,
                             (v - a.camera.cy()) / a.camera.fy() * z_a, z_a);
    } else {
      p_Ca = a.camera.BackProject(Eigen::Vector2d(u, v), z_a);
    }
    const Eigen::Vector3d p_Cb = R * p_Ca + t;
    if (p_Cb.z() <= 1e-6) continue;
    Eigen::Vector2d uv_b;
    if (undistorted_b) {
      uv_b = Eigen::Vector2d(b.camera.fx() * p_Cb.x() / p_Cb.z() + b.camera.cx(),
                             b.camera.fy() * p_Cb.y() / p_Cb.z() + b.camera.cy());
    } else {
      uv_b = b.camera.Project(p_Cb);
    }
    const int ub = static_cast<int>(std::lround(uv_b.x()));
    const int vb = static_cast<int>(std::lround(uv_b.y()));
    if (ub < 0 || vb < 0 || ub >= width_b || vb >= height_b) continue;
    const uint16_t depth_b = b.depth_mm.at<uint16_t>(vb, ub);
    if (depth_b == 0) continue;
    const double projected_mm = p_Cb.z() * 1000.0;
    if (depth_b < projected_mm - tolerance_mm) continue;  // occluded in B
    if (depth_b > projected_mm + gap_mm) continue;        // across a depth edge
    result.flat_a.push_back(flat);
    result.flat_b.push_back(vb * width_b + ub);
  }
  return result;
}

}  // namespace don::training
