#include "core/grasp/depth_at_match.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "absl/strings/str_format.h"

namespace don::grasp {

absl::StatusOr<MatchPoint> DepthAtMatch(const cv::Mat& depth_mm,
                                        const geometry::PinholeCamera& camera,
                                        const geometry::RigidTransform& X_WC,
                                        const Eigen::Vector2d& uv,
                                        const DepthAtMatchOptions& options) {
  if (depth_mm.type() != CV_16UC1) {
    return absl::InvalidArgumentError(
        absl::StrFormat("depth image has OpenCV type %d, expected CV_16UC1", depth_mm.type()));
  }
  if (depth_mm.cols != camera.width() || depth_mm.rows != camera.height()) {
    return absl::InvalidArgumentError(absl::StrFormat("depth image is %dx%d, camera is %dx%d",
                                                      depth_mm.cols, depth_mm.rows, camera.width(),
                                                      camera.height()));
  }
  if (!uv.allFinite() || !camera.Contains(uv)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "pixel (%.1f, %.1f) outside %dx%d image", uv.x(), uv.y(), camera.width(), camera.height()));
  }
  if (options.box_half_size_px < 0) {
    return absl::InvalidArgumentError(
        absl::StrFormat("box_half_size_px %d < 0", options.box_half_size_px));
  }
  const int u0 = static_cast<int>(std::lround(uv.x()));
  const int v0 = static_cast<int>(std::lround(uv.y()));
  const int r = options.box_half_size_px;
  double best_m = std::numeric_limits<double>::infinity();
  int valid = 0;
  for (int v = std::max(0, v0 - r); v <= std::min(depth_mm.rows - 1, v0 + r); ++v) {
    const uint16_t* row = depth_mm.ptr<uint16_t>(v);
    for (int u = std::max(0, u0 - r); u <= std::min(depth_mm.cols - 1, u0 + r); ++u) {
      if (row[u] == 0) continue;
      const double depth_m = row[u] * 1e-3;
      if (depth_m < options.min_depth_m || depth_m > options.max_depth_m) continue;
      ++valid;
      best_m = std::min(best_m, depth_m);
    }
  }
  if (valid == 0) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "depth invalid: no valid depth in [%.2f, %.2f] m in the %dx%d box around pixel (%d, %d)",
        options.min_depth_m, options.max_depth_m, 2 * r + 1, 2 * r + 1, u0, v0));
  }
  MatchPoint point;
  point.uv = uv;
  point.depth_m = best_m;
  point.p_C = camera.BackProject(uv, best_m);
  point.p_W = X_WC * point.p_C;
  point.valid_pixels = valid;
  return point;
}

}  // namespace don::grasp
