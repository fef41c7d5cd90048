#pragma once
// Hand-eye calibration of a wrist camera against a fixed chessboard: estimates X_EC (camera in
// the end-effector frame) and X_WB (board in the world) from the robot's reported poses X_WE_i
// and the board's corners seen in each view.
//
// Frames: W robot base, E end effector (flange), C camera (OpenCV: x right, y down, z forward),
// B the board (calib/chessboard.h: origin at the first inner corner, z into the board). Metres.
//
// Method.
//  1. Per view, solvePnP gives X_CB_i (board in camera) from the corners and the intrinsics.
//  2. Closed form (cv::calibrateHandEye, AX = XB with A = X_EiEj from the robot and
//     B = X_CiCj from the board): Tsai, Park, Horaud and Daniilidis are all tried; the
//     one whose X_EC (with the board pose X_WB averaged over the views) reprojects best wins.
//  3. Refinement: minimise the robust reprojection error over all corners Q of all views i,
//        sum_iQ rho(|| pi(X_EC^-1 (X_WE_i D_i)^-1 X_WB p_BQ) - uv_iQ ||^2 / sigma_px^2)
//          + sum_i || D_i ||^2_(pose prior),
//     over X_EC, X_WB and a small correction D_i of each reported end-effector pose (a
//     Gaussian prior with the robot's pose noise; held at identity when that noise is set to
//     zero), with Ceres (Levenberg-Marquardt) and rho Huber or Cauchy. The intrinsics pi are
//     fixed.
//  Parameterisation and uncertainty: X_EC = (R0 Exp(w), p0 + t) about the current estimate
//  (R0, p0): w is a rotation vector in C (radians), t a translation in E (metres), and likewise
//  for X_WB and D_i. The reported standard deviations are the square roots of the diagonal of
//  (J^T J)^-1 for (w, t) of X_EC at the optimum (ceres::Covariance over the whitened, robustly
//  weighted residuals, so marginalised over X_WB and the D_i; first order in w), scaled up when
//  the observed corner noise (1.4826 x the median absolute residual) exceeds corner_sigma_px.
//  Views that all look at one point from a narrow cone determine the rotation about the optical
//  axis poorly (it trades against the board pose); tilt the views by 30 degrees or more.
//
// Observability: rotations about a single axis (or none: pure translation) leave part of X_EC
// undetermined, so the end-effector rotations between views must span two non-parallel axes,
// each by at least `min_rotation_deg`; otherwise SolveHandEye() fails with INVALID_ARGUMENT.
//
// Thread-safe: free functions without shared state.

#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "core/calib/chessboard.h"
#include "core/geometry/camera.h"
#include "core/geometry/rigid_transform.h"

namespace don::calib {

/// One view: the end-effector pose the robot reported and the board's corners in the image.
struct HandEyeView {
  std::string name;  ///< for messages
  geometry::RigidTransform X_WE = geometry::RigidTransform::Identity();
  /// Canonically ordered corners (DetectChessboard), pixels; board.num_corners() of them.
  std::vector<Eigen::Vector2d> corners_px;
};

struct HandEyeOptions {
  ChessboardGeometry board;
  int min_views = 3;  ///< >= 3 (two relative motions)
  /// Least rotation between two views that counts as a motion, and least angle between two
  /// such motions' axes (both degrees).
  double min_rotation_deg = 5.0;
  double min_axis_angle_deg = 10.0;
  enum class Loss { kNone, kHuber, kCauchy };
  Loss loss = Loss::kHuber;
  double loss_scale_px = 1.0;  ///< residuals beyond this many pixels are down-weighted
  /// Noise model. Corner detection noise (1 sigma per coordinate, pixels), and the noise of the
  /// robot's reported X_WE (1 sigma per axis, in E): each view then gets a correction of its
  /// pose with this Gaussian prior, estimated jointly (a pose error is correlated over all of a
  /// view's corners; treating X_WE as exact lets it bias X_EC). Zero pose sigmas: X_WE exact.
  double corner_sigma_px = 0.3;
  double pose_sigma_translation_m = 0.0006;
  double pose_sigma_rotation_deg = 0.06;
  int max_iterations = 100;
};

struct HandEyeResult {
  geometry::RigidTransform X_EC = geometry::RigidTransform::Identity();  ///< refined
  geometry::RigidTransform X_WB = geometry::RigidTransform::Identity();  ///< refined
  geometry::RigidTransform X_EC_closed_form = geometry::RigidTransform::Identity();
  std::string closed_form_method;  ///< "tsai", "park", "horaud" or "daniilidis"
  double closed_form_rms_px = 0;   ///< reprojection RMS of the closed form (+ averaged X_WB)
  double rms_px = 0;            ///< reprojection RMS after refinement, all corners, reported X_WE
  double corrected_rms_px = 0;  ///< the same with the estimated per-view pose corrections
  /// RMS of the estimated per-view corrections of the reported X_WE (rotation, translation).
  double pose_correction_rms_deg = 0;
  double pose_correction_rms_mm = 0;
  std::vector<double> view_rms_px;  ///< per view, input order
  /// 1-sigma uncertainty of X_EC: rotation about C's x, y, z axes (degrees) and translation
  /// along E's x, y, z axes (millimetres), and their root-sum-squares.
  Eigen::Vector3d rotation_std_deg = Eigen::Vector3d::Zero();
  Eigen::Vector3d translation_std_mm = Eigen::Vector3d::Zero();
  double rotation_std_total_deg = 0;
  double translation_std_total_mm = 0;
  int num_views = 0;
  int num_corners = 0;
  int iterations = 0;
};

/// Solves X_EC and X_WB (see the file comment). INVALID_ARGUMENT for fewer than `min_views`
/// views, a view with the wrong number of corners, or degenerate motion (the message gives the
/// largest rotation and axis spread found); FAILED_PRECONDITION when a view's board pose cannot
/// be found or the solver fails.
absl::StatusOr<HandEyeResult> SolveHandEye(const geometry::PinholeCamera& camera,
                                           const std::vector<HandEyeView>& views,
                                           const HandEyeOptions& options = {});

}  // namespace don::calib
