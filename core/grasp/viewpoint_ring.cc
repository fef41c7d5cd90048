#include "core/grasp/viewpoint_ring.h"

#include <cmath>

#include "absl/strings/str_format.h"

namespace don::grasp {

absl::StatusOr<std::vector<geometry::RigidTransform>> ViewpointRing(
    const ViewpointRingOptions& options) {
  if (options.count < 1 || options.count > kMaxViewpoints) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "viewpoint_count is %d; it must be in [1, %d]", options.count, kMaxViewpoints));
  }
  if (!(options.view_distance_m > 0 && std::isfinite(options.view_distance_m)) ||
      !std::isfinite(options.view_elevation_rad) || !std::isfinite(options.look_height_m) ||
      !options.target_W.allFinite()) {
    return absl::InvalidArgumentError(
        absl::StrFormat("viewpoint ring: view_distance_m %g must be > 0 and every value finite",
                        options.view_distance_m));
  }
  std::vector<geometry::RigidTransform> viewpoints;
  const Eigen::Vector3d look_at_W = options.target_W + Eigen::Vector3d(0, 0, options.look_height_m);
  const double horizontal = options.view_distance_m * std::cos(options.view_elevation_rad);
  const double vertical = options.view_distance_m * std::sin(options.view_elevation_rad);
  for (int i = 0; i < options.count; ++i) {
    const double azimuth = M_PI + 2.0 * M_PI * i / options.count;
    const Eigen::Vector3d p_WEye =
        look_at_W +
        Eigen::Vector3d(horizontal * std::cos(azimuth), horizontal * std::sin(azimuth), vertical);
    viewpoints.push_back(geometry::LookAt(p_WEye, look_at_W));
  }
  return viewpoints;
}

}  // namespace don::grasp
