#pragma once
// The 3D point of a matched pixel, read from raw sensor depth (paper appendix C: "the minimum
// valid depth in a small box around the match").
//
// Why the minimum: raw depth has holes (0) and flying pixels at object edges whose depth lies
// behind the object; the nearest valid surface in a small box is the object the match lies on.
// The matched pixel itself (not the pixel the depth came from) is back-projected at that depth.
//
// Frames and units: depth_mm is CV_16UC1 in millimetres, 0 = invalid, depth = z in C (the
// DON dataset's depth PNG convention, geometry/camera.h). The camera frame C is OpenCV's (x
// right, y down, z forward); X_WC is the camera's pose in the world W; results in metres.
// Thread-safe: a pure function.

#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "core/geometry/camera.h"
#include "core/geometry/rigid_transform.h"
#include "opencv2/core.hpp"

namespace don::grasp {

struct DepthAtMatchOptions {
  /// The box is (2 * box_half_size_px + 1)^2 pixels centred on the (rounded) match; 2 -> 5x5.
  int box_half_size_px = 2;
  /// Depths outside [min_depth_m, max_depth_m] count as invalid (sensor range).
  double min_depth_m = 0.1;
  double max_depth_m = 5.0;
};

/// A matched pixel lifted to 3D.
struct MatchPoint {
  Eigen::Vector2d uv = Eigen::Vector2d::Zero();   ///< the matched pixel
  double depth_m = 0;                             ///< z in C used for the back-projection
  Eigen::Vector3d p_C = Eigen::Vector3d::Zero();  ///< the point in the camera frame
  Eigen::Vector3d p_W = Eigen::Vector3d::Zero();  ///< the same point in the world frame
  int valid_pixels = 0;  ///< valid depths seen in the box (a confidence hint)
};

/// Lifts pixel `uv` of a depth image to 3D.
/// INVALID_ARGUMENT: depth_mm not CV_16UC1, its size differs from the camera's, the pixel is
/// outside the image, or box_half_size_px < 0.
/// FAILED_PRECONDITION ("depth invalid"): no valid depth in the box.
absl::StatusOr<MatchPoint> DepthAtMatch(const cv::Mat& depth_mm,
                                        const geometry::PinholeCamera& camera,
                                        const geometry::RigidTransform& X_WC,
                                        const Eigen::Vector2d& uv,
                                        const DepthAtMatchOptions& options = {});

}  // namespace don::grasp
