#pragma once
// A point cloud of the scene fused from the robot's RGBD frames, for grasp planning.
//
// Each frame's raw depth is back-projected through the camera (depth = z in C, millimetres,
// 0 = invalid) and moved to the world frame with the frame's X_WC; the union is voxel-
// downsampled (one point per occupied voxel: the centroid of its points). No normals, no
// surface reconstruction: the grasp planner estimates normals itself.
//
// Frames and units: points in W, metres, float. Thread-safe: a pure function.

#include <optional>
#include <vector>

#include "Eigen/Core"
#include "Eigen/Geometry"
#include "absl/status/statusor.h"
#include "core/geometry/camera.h"
#include "core/robot/robot.h"

namespace don::grasp {

struct PointCloudOptions {
  double voxel_size_m = 0.004;  ///< > 0
  int pixel_stride = 1;         ///< use every n-th pixel in u and v (>= 1)
  double min_depth_m = 0.1;
  double max_depth_m = 2.0;
  /// Keep only points inside this box in W (e.g. the workspace above the table); none = all.
  std::optional<Eigen::AlignedBox3d> crop_W;
  /// Keep only points within crop_radius_m of crop_centre_W (e.g. what the grasp planner can
  /// reach); <= 0 = all. Cropping happens before the voxel grid, whose voxels are aligned to
  /// multiples of voxel_size_m in W, so a voxel that lies inside the crop gets the same points.
  Eigen::Vector3d crop_centre_W = Eigen::Vector3d::Zero();
  double crop_radius_m = 0;
};

/// Fuses the frames (all seen by `camera`) into one downsampled cloud in W.
/// INVALID_ARGUMENT: no frames, a depth image that is not CV_16UC1 of the camera's size, or
/// bad options (among them a non-finite crop radius, or a non-finite centre of a ball crop).
/// The result may be empty (nothing valid in range).
absl::StatusOr<std::vector<Eigen::Vector3f>> FusePointCloud(
    const std::vector<robot::RgbdFrame>& frames, const geometry::PinholeCamera& camera,
    const PointCloudOptions& options = {});

}  // namespace don::grasp
