#pragma once
// Multi-view triangulation of one matched point, robust to wrong matches.
//
// What it is for: the robot sees the user's target point from a few viewpoints; each view gives
// a best-match pixel (and, where the sensor had depth there, a 3D point from DepthAtMatch). Some
// matches are wrong (another part of the object, another object). This finds the one point p_W
// that the good views agree on, says which views those are, and how certain the point is.
//
// Model. For view i with camera pose X_WC_i and observed pixel uv_i, let (x_i, y_i) be the
// undistorted normalised coordinates of uv_i (PinholeCamera::Ray) and p_C = X_WC_i^-1 p_W. The
// whitened residuals are
//   reprojection (2):  [fx (p_C.x / p_C.z - x_i), fy (p_C.y / p_C.z - y_i)] / pixel_sigma_px
//   depth (1, when the view has a depth point q_W):  (p_C.z - (X_WC_i^-1 q_W).z) / depth_sigma_m
// (the reprojection residual is in pixels up to lens distortion: the observation is undistorted
// once, so the cost needs no distortion model; depth noise lies along the optical axis, the
// lateral position of a depth point is the same pixel's ray). Each view's residual block goes
// through a robust loss rho (Cauchy or Huber, scale `loss_scale` in sigmas) and Ceres minimises
//   sum_i rho(|r_i|^2)  over p_W (3 parameters).
//
// Outliers. A robust loss alone does not survive 2 gross outliers out of 5 from a bad start, so:
//  1. Hypotheses: every depth point, and the midpoint of the closest approach of every pair of
//     rays meeting at >= min_ray_angle_deg; each is scored by how many views it explains
//     (reprojection <= max_reprojection_px and depth error <= max_depth_error_m); ties go to the
//     smaller sum of truncated squared errors.
//  2. Refine on the inliers with Ceres; recompute every view's errors at the new point; the
//     inliers are again the views within both thresholds. Repeat until the set is stable.
// Uncertainty: covariance of p_W = (J^T J)^-1 at the optimum over the inlier views
// (ceres::Covariance, whitened residuals, so it is in m^2 when the sigmas are right);
// std_dev_m is the square root of its largest eigenvalue (the worst direction, usually along
// the rays).
//
// Observability: one view without depth leaves the distance along the ray free, as do views
// whose rays are near-parallel: FAILED_PRECONDITION then (see Triangulate()).
// Thread-safe: a pure function.

#include <optional>
#include <vector>

#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "core/geometry/camera.h"
#include "core/geometry/rigid_transform.h"

namespace don::grasp {

/// One view's observation of the point.
struct TriangulationView {
  geometry::PinholeCamera camera = geometry::PinholeCamera::Carmine();
  geometry::RigidTransform X_WC = geometry::RigidTransform::Identity();  ///< camera in W
  Eigen::Vector2d uv = Eigen::Vector2d::Zero();  ///< matched pixel (u right, v down)
  /// The point from depth at the match (DepthAtMatch::p_W), metres; absent when depth was invalid.
  std::optional<Eigen::Vector3d> p_W_depth;
  /// Descriptor distance of the match; carried for reporting, not used in the cost.
  double match_distance = 0;
};

struct TriangulationOptions {
  enum class Loss { kCauchy, kHuber };
  double pixel_sigma_px = 2.0;   ///< match noise, pixels (> 0)
  double depth_sigma_m = 0.005;  ///< depth noise along the optical axis, metres (> 0)
  Loss loss = Loss::kCauchy;
  double loss_scale = 3.0;  ///< in sigmas of the whitened residual (> 0)
  /// Thresholds that make a view an outlier at the current estimate.
  double max_reprojection_px = 8.0;
  double max_depth_error_m = 0.02;
  /// Two rays closer than this to parallel do not make a hypothesis.
  double min_ray_angle_deg = 2.0;
  /// The point is refused (FAILED_PRECONDITION) when its std_dev_m exceeds this.
  double max_std_dev_m = 0.05;
  int max_rounds = 5;  ///< refine / re-classify rounds
};

struct TriangulatedPoint {
  Eigen::Vector3d p_W = Eigen::Vector3d::Zero();
  Eigen::Matrix3d covariance_W = Eigen::Matrix3d::Zero();  ///< m^2, in W
  double std_dev_m = 0;            ///< sqrt of covariance_W's largest eigenvalue
  std::vector<int> inlier_views;   ///< indices into the input, ascending
  std::vector<int> outlier_views;  ///< indices into the input, ascending
  /// Per input view at p_W: reprojection error (pixels; +inf if p_W is behind the camera) and
  /// depth error (metres, z in C; NaN for views without depth).
  std::vector<double> reprojection_error_px;
  std::vector<double> depth_error_m;
};

/// Estimates the point.
/// INVALID_ARGUMENT: no views, non-finite input, a pixel outside its image, non-positive sigmas.
/// FAILED_PRECONDITION: the point is unobservable (one view without depth, near-parallel rays
/// and no depth), no hypothesis explains any view, or the result is too uncertain.
absl::StatusOr<TriangulatedPoint> Triangulate(const std::vector<TriangulationView>& views,
                                              const TriangulationOptions& options = {});

}  // namespace don::grasp
