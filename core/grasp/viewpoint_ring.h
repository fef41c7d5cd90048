#pragma once
// The search views of GraspPoint: `count` cameras evenly spaced in azimuth on a circle around
// the workspace centre, `view_distance_m` from a point `look_height_m` above it, at
// `view_elevation_rad` above the table, all looking at that point. The first view looks from
// the robot's side (-x of the centre); the rest go around counter-clockwise seen from above.
//
// One ring for every front end (`don grasp`, GraspingService). Frames: W robot base (z up),
// C camera (OpenCV: x right, y down, z forward). Metres, radians. Plain function; thread-safe.

#include <vector>

#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "core/geometry/rigid_transform.h"

namespace don::grasp {

struct ViewpointRingOptions {
  Eigen::Vector3d target_W = Eigen::Vector3d(0.6, 0.0, 0.0);  ///< workspace centre, on the table
  double view_distance_m = 0.55;
  double view_elevation_rad = 0.9;
  double look_height_m = 0.05;
  int count = 4;  ///< in [1, kMaxViewpoints]
};

inline constexpr int kMaxViewpoints = 16;

/// Camera poses X_WC of the ring. INVALID_ARGUMENT naming `viewpoint_count` for a count
/// outside [1, kMaxViewpoints], or a non-finite or non-positive distance.
absl::StatusOr<std::vector<geometry::RigidTransform>> ViewpointRing(
    const ViewpointRingOptions& options);

}  // namespace don::grasp
