#include "core/calib/hand_eye.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "ceres/ceres.h"
#include "ceres/rotation.h"
#include "core/common/status_macros.h"
#include "opencv2/calib3d.hpp"
#include "opencv2/core/eigen.hpp"

namespace don::calib {
namespace {

using geometry::RigidTransform;

constexpr double kDegPerRad = 180.0 / M_PI;

// Reprojection of one board corner in one view (see hand_eye.h for the parameterisation).
//
//   p_WQ = R_WB0 Exp(w_WB) p_BQ + p_WB0 + t_WB
//   p_EQ = Exp(w_E)^T (X_EW p_WQ - t_E)     (X_EW = reported X_WE^-1; the view's correction
//                                             (w_E, t_E) makes the true X_WE = X_WE (Exp(w_E),
//                                             t_E))
//   p_CQ = Exp(w_EC)^T R_EC0^T (p_EQ - p_EC0 - t_EC)
//   (u, v) = plumb-bob projection of p_CQ (geometry/camera.h),
//   residual = ((u, v) - observed) / corner_sigma_px   (whitened).
// Parameter blocks: ec = (w_EC, t_EC), wb = (w_WB, t_WB), ee = (w_E, t_E), 6 doubles each,
// rotation first.
struct ReprojectionCost {
  ReprojectionCost(const Eigen::Vector2d& observed_px, const Eigen::Vector3d& p_BQ,
                   const RigidTransform& X_EW, const RigidTransform& X_EC0,
                   const RigidTransform& X_WB0, const geometry::PinholeCamera& camera,
                   double inverse_sigma_px)
      : observed_px(observed_px),
        p_BQ(p_BQ),
        X_EW(X_EW),
        X_EC0(X_EC0),
        X_WB0(X_WB0),
        fx(camera.fx()),
        fy(camera.fy()),
        cx(camera.cx()),
        cy(camera.cy()),
        d(camera.distortion()),
        inverse_sigma_px(inverse_sigma_px) {}

  template <typename T>
  bool operator()(const T* ec, const T* wb, const T* ee, T* residual) const {
    const T p_B[3] = {T(p_BQ.x()), T(p_BQ.y()), T(p_BQ.z())};
    T q[3];
    ceres::AngleAxisRotatePoint(wb, p_B, q);
    const Eigen::Matrix<T, 3, 1> p_W0 =
        X_WB0.linear().cast<T>() * Eigen::Matrix<T, 3, 1>(q[0], q[1], q[2]);
    const Eigen::Matrix<T, 3, 1> p_WQ =
        p_W0 + X_WB0.translation().cast<T>() + Eigen::Matrix<T, 3, 1>(wb[3], wb[4], wb[5]);
    const Eigen::Matrix<T, 3, 1> p_EQ_reported = X_EW.linear().cast<T>() * p_WQ +
                                                 X_EW.translation().cast<T>() -
                                                 Eigen::Matrix<T, 3, 1>(ee[3], ee[4], ee[5]);
    const T minus_w_E[3] = {-ee[0], -ee[1], -ee[2]};
    const T reported[3] = {p_EQ_reported(0), p_EQ_reported(1), p_EQ_reported(2)};
    T corrected[3];
    ceres::AngleAxisRotatePoint(minus_w_E, reported, corrected);
    const Eigen::Matrix<T, 3, 1> p_EQ(corrected[0], corrected[1], corrected[2]);
    const Eigen::Matrix<T, 3, 1> p_rel =
        X_EC0.linear().transpose().cast<T>() *
        (p_EQ - X_EC0.translation().cast<T>() - Eigen::Matrix<T, 3, 1>(ec[3], ec[4], ec[5]));
    const T minus_w[3] = {-ec[0], -ec[1], -ec[2]};
    const T rel[3] = {p_rel(0), p_rel(1), p_rel(2)};
    T p_C[3];
    ceres::AngleAxisRotatePoint(minus_w, rel, p_C);
    if (!(p_C[2] > T(1e-6))) return false;  // behind the camera
    const T x = p_C[0] / p_C[2], y = p_C[1] / p_C[2];
    const T r2 = x * x + y * y;
    const T radial = T(1) + r2 * (T(d.k1) + r2 * (T(d.k2) + r2 * T(d.k3)));
    const T xd = x * radial + T(2 * d.p1) * x * y + T(d.p2) * (r2 + T(2) * x * x);
    const T yd = y * radial + T(d.p1) * (r2 + T(2) * y * y) + T(2 * d.p2) * x * y;
    residual[0] = (T(fx) * xd + T(cx) - T(observed_px.x())) * T(inverse_sigma_px);
    residual[1] = (T(fy) * yd + T(cy) - T(observed_px.y())) * T(inverse_sigma_px);
    return true;
  }

  static ceres::CostFunction* Create(const Eigen::Vector2d& observed_px,
                                     const Eigen::Vector3d& p_BQ, const RigidTransform& X_EW,
                                     const RigidTransform& X_EC0, const RigidTransform& X_WB0,
                                     const geometry::PinholeCamera& camera,
                                     double inverse_sigma_px) {
    return new ceres::AutoDiffCostFunction<ReprojectionCost, 2, 6, 6, 6>(
        new ReprojectionCost(observed_px, p_BQ, X_EW, X_EC0, X_WB0, camera, inverse_sigma_px));
  }

  Eigen::Vector2d observed_px;
  Eigen::Vector3d p_BQ;
  RigidTransform X_EW, X_EC0, X_WB0;
  double fx, fy, cx, cy;
  geometry::Distortion d;
  double inverse_sigma_px;
};

// Gaussian prior on a view's pose correction (w_E, t_E): residual = (w_E / sigma_rad,
// t_E / sigma_m), whitened like the reprojection residuals.
struct PoseCorrectionPrior {
  template <typename T>
  bool operator()(const T* ee, T* residual) const {
    for (int k = 0; k < 3; ++k) residual[k] = ee[k] * T(inverse_sigma_rad);
    for (int k = 3; k < 6; ++k) residual[k] = ee[k] * T(inverse_sigma_m);
    return true;
  }
  static ceres::CostFunction* Create(double sigma_rad, double sigma_m) {
    return new ceres::AutoDiffCostFunction<PoseCorrectionPrior, 6, 6>(
        new PoseCorrectionPrior{1.0 / sigma_rad, 1.0 / sigma_m});
  }
  double inverse_sigma_rad, inverse_sigma_m;
};

// X0 perturbed by a parameter block (w, t): (R0 Exp(w), p0 + t).
RigidTransform Perturbed(const RigidTransform& X0, const double* block) {
  RigidTransform X = X0;
  const Eigen::Vector3d w(block[0], block[1], block[2]);
  if (w.norm() > 0) X.linear() = X0.linear() * Eigen::AngleAxisd(w.norm(), w.normalized());
  X.translation() += Eigen::Vector3d(block[3], block[4], block[5]);
  return X;
}

Eigen::Vector3d RotationVector(const Eigen::Matrix3d& R) {
  const Eigen::AngleAxisd aa(R);
  return aa.angle() * aa.axis();
}

cv::Mat ToCv(const Eigen::Matrix3d& R) {
  cv::Mat m;
  cv::eigen2cv(R, m);
  return m;
}
cv::Mat ToCv(const Eigen::Vector3d& v) {
  cv::Mat m;
  cv::eigen2cv(v, m);
  return m;
}

// Mean of poses: translations averaged, rotations by the normalised sign-aligned quaternion sum.
RigidTransform MeanPose(const std::vector<RigidTransform>& poses) {
  Eigen::Vector3d p = Eigen::Vector3d::Zero();
  Eigen::Vector4d q_sum = Eigen::Vector4d::Zero();
  const Eigen::Quaterniond q0(poses.front().linear());
  for (const RigidTransform& X : poses) {
    p += X.translation();
    Eigen::Quaterniond q(X.linear());
    if (q.dot(q0) < 0) q.coeffs() *= -1;
    q_sum += q.coeffs();
  }
  RigidTransform mean = RigidTransform::Identity();
  mean.linear() = Eigen::Quaterniond(q_sum.normalized()).toRotationMatrix();
  mean.translation() = p / poses.size();
  return mean;
}

// Squared reprojection errors per view for given X_EC, X_WB.
std::vector<double> ViewSquaredErrors(const geometry::PinholeCamera& camera,
                                      const std::vector<HandEyeView>& views,
                                      const std::vector<Eigen::Vector3d>& p_B,
                                      const RigidTransform& X_EC, const RigidTransform& X_WB) {
  std::vector<double> sums;
  for (const HandEyeView& view : views) {
    const RigidTransform X_CB = X_EC.inverse() * view.X_WE.inverse() * X_WB;
    double sum = 0;
    for (size_t k = 0; k < p_B.size(); ++k) {
      const Eigen::Vector3d p_C = X_CB * p_B[k];
      if (p_C.z() <= 1e-6) {
        sum += 1e12;  // behind the camera: an unusable estimate
        continue;
      }
      sum += (camera.Project(p_C) - view.corners_px[k]).squaredNorm();
    }
    sums.push_back(sum);
  }
  return sums;
}

double Rms(const std::vector<double>& squared_sums, int corners_per_view) {
  double total = 0;
  for (double s : squared_sums) total += s;
  return std::sqrt(total / (squared_sums.size() * corners_per_view));
}

absl::Status CheckMotion(const std::vector<HandEyeView>& views, const HandEyeOptions& options) {
  // Rotation axes (in E) of all pairwise relative rotations larger than min_rotation_deg.
  std::vector<Eigen::Vector3d> axes;
  double largest_deg = 0;
  for (size_t i = 0; i < views.size(); ++i) {
    for (size_t j = i + 1; j < views.size(); ++j) {
      const Eigen::AngleAxisd aa(views[i].X_WE.linear().transpose() * views[j].X_WE.linear());
      largest_deg = std::max(largest_deg, aa.angle() * kDegPerRad);
      if (aa.angle() * kDegPerRad >= options.min_rotation_deg) axes.push_back(aa.axis());
    }
  }
  if (axes.empty()) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "degenerate hand-eye motion: the end effector rotates at most %.2f deg between the %d "
        "views (pure translation); rotate by at least %.1f deg about two non-parallel axes",
        largest_deg, static_cast<int>(views.size()), options.min_rotation_deg));
  }
  double spread_deg = 0;
  for (size_t a = 0; a < axes.size(); ++a) {
    for (size_t b = a + 1; b < axes.size(); ++b) {
      const double angle = std::asin(std::min(1.0, axes[a].cross(axes[b]).norm())) * kDegPerRad;
      spread_deg = std::max(spread_deg, angle);
    }
  }
  if (spread_deg < options.min_axis_angle_deg) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "degenerate hand-eye motion: all rotations between views are about one axis (largest "
        "angle between rotation axes %.2f deg, need %.1f); rotate about two non-parallel axes",
        spread_deg, options.min_axis_angle_deg));
  }
  return absl::OkStatus();
}

struct Problem {
  explicit Problem(size_t num_views) : ee(num_views) {}
  ceres::Problem problem;
  std::array<double, 6> ec{}, wb{};
  std::vector<std::array<double, 6>> ee;  // per view; sized once (Ceres keeps pointers)
};

void BuildProblem(const geometry::PinholeCamera& camera, const std::vector<HandEyeView>& views,
                  const std::vector<Eigen::Vector3d>& p_B, const RigidTransform& X_EC0,
                  const RigidTransform& X_WB0, const HandEyeOptions& options, Problem* p) {
  const double inverse_sigma_px = 1.0 / options.corner_sigma_px;
  const double loss_scale = options.loss_scale_px * inverse_sigma_px;  // whitened units
  const bool model_pose_noise =
      options.pose_sigma_translation_m > 0 && options.pose_sigma_rotation_deg > 0;
  for (size_t i = 0; i < views.size(); ++i) {
    const RigidTransform X_EW = views[i].X_WE.inverse();
    for (size_t k = 0; k < p_B.size(); ++k) {
      ceres::LossFunction* loss = nullptr;
      if (options.loss == HandEyeOptions::Loss::kHuber) {
        loss = new ceres::HuberLoss(loss_scale);
      } else if (options.loss == HandEyeOptions::Loss::kCauchy) {
        loss = new ceres::CauchyLoss(loss_scale);
      }
      p->problem.AddResidualBlock(ReprojectionCost::Create(views[i].corners_px[k], p_B[k], X_EW,
                                                           X_EC0, X_WB0, camera, inverse_sigma_px),
                                  loss, p->ec.data(), p->wb.data(), p->ee[i].data());
    }
    if (model_pose_noise) {
      p->problem.AddResidualBlock(
          PoseCorrectionPrior::Create(options.pose_sigma_rotation_deg / kDegPerRad,
                                      options.pose_sigma_translation_m),
          nullptr, p->ee[i].data());
    } else {
      p->problem.SetParameterBlockConstant(p->ee[i].data());
    }
  }
}

absl::Status ValidateInput(const std::vector<HandEyeView>& views, const HandEyeOptions& options) {
  DON_RETURN_IF_ERROR(options.board.Validate());
  const int min_views = std::max(3, options.min_views);
  if (static_cast<int>(views.size()) < min_views) {
    return absl::InvalidArgumentError(
        absl::StrFormat("%d views given; hand-eye calibration needs at least %d",
                        static_cast<int>(views.size()), min_views));
  }
  const int n = options.board.num_corners();
  for (const HandEyeView& view : views) {
    if (static_cast<int>(view.corners_px.size()) != n) {
      return absl::InvalidArgumentError(
          absl::StrFormat("view '%s' has %d corners; the %d x %d board has %d", view.name,
                          static_cast<int>(view.corners_px.size()), options.board.inner_cols,
                          options.board.inner_rows, n));
    }
  }
  if (!(options.corner_sigma_px > 0) || options.pose_sigma_translation_m < 0 ||
      options.pose_sigma_rotation_deg < 0 || !(options.loss_scale_px > 0)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "hand-eye noise options must be positive: corner_sigma_px %g, loss_scale_px %g, "
        "pose_sigma_translation_m %g, pose_sigma_rotation_deg %g",
        options.corner_sigma_px, options.loss_scale_px, options.pose_sigma_translation_m,
        options.pose_sigma_rotation_deg));
  }
  return CheckMotion(views, options);
}

// Step 1: the board's pose in the camera in each view (PnP), and the poses in OpenCV's form for
// calibrateHandEye.
struct BoardPoses {
  std::vector<RigidTransform> X_CB;
  std::vector<cv::Mat> R_WE, t_WE, R_CB, t_CB;
};

absl::StatusOr<BoardPoses> BoardPosesInCamera(const geometry::PinholeCamera& camera,
                                              const std::vector<HandEyeView>& views,
                                              const std::vector<Eigen::Vector3d>& p_B) {
  std::vector<cv::Point3d> object;
  for (const Eigen::Vector3d& p : p_B) object.emplace_back(p.x(), p.y(), p.z());
  cv::Mat K;
  cv::eigen2cv(camera.K(), K);
  const std::array<double, 5> d = camera.distortion().AsArray();
  const cv::Mat distortion(1, 5, CV_64F, const_cast<double*>(d.data()));
  BoardPoses poses;
  poses.X_CB.resize(views.size());
  for (size_t i = 0; i < views.size(); ++i) {
    std::vector<cv::Point2d> image;
    for (const Eigen::Vector2d& c : views[i].corners_px) image.emplace_back(c.x(), c.y());
    cv::Mat rvec, tvec;
    if (!cv::solvePnP(object, image, K, distortion, rvec, tvec, false, cv::SOLVEPNP_ITERATIVE)) {
      return absl::FailedPreconditionError(
          absl::StrCat("cannot find the board pose in view '", views[i].name, "'"));
    }
    cv::Mat R;
    cv::Rodrigues(rvec, R);
    Eigen::Matrix3d R_eigen;
    cv::cv2eigen(R, R_eigen);
    poses.X_CB[i].setIdentity();
    poses.X_CB[i].linear() = R_eigen;
    poses.X_CB[i].translation() =
        Eigen::Vector3d(tvec.at<double>(0), tvec.at<double>(1), tvec.at<double>(2));
    poses.R_WE.push_back(ToCv(Eigen::Matrix3d(views[i].X_WE.linear())));
    poses.t_WE.push_back(ToCv(Eigen::Vector3d(views[i].X_WE.translation())));
    poses.R_CB.push_back(R.clone());
    poses.t_CB.push_back(tvec.clone());
  }
  return poses;
}

// Step 2: OpenCV's four closed forms; the one with the lowest reprojection RMS is kept
// (result's X_EC_closed_form, closed_form_method, closed_form_rms_px). Returns its X_WB.
absl::StatusOr<RigidTransform> BestClosedForm(const geometry::PinholeCamera& camera,
                                              const std::vector<HandEyeView>& views,
                                              const std::vector<Eigen::Vector3d>& p_B,
                                              const BoardPoses& poses, HandEyeResult* result) {
  const int n = static_cast<int>(p_B.size());
  const std::array<std::pair<cv::HandEyeCalibrationMethod, const char*>, 4> methods = {{
      {cv::CALIB_HAND_EYE_TSAI, "tsai"},
      {cv::CALIB_HAND_EYE_PARK, "park"},
      {cv::CALIB_HAND_EYE_HORAUD, "horaud"},
      {cv::CALIB_HAND_EYE_DANIILIDIS, "daniilidis"},
  }};
  double best_rms = std::numeric_limits<double>::infinity();
  RigidTransform best_X_WB = RigidTransform::Identity();
  for (const auto& [method, name] : methods) {
    cv::Mat R_EC, t_EC;
    cv::calibrateHandEye(poses.R_WE, poses.t_WE, poses.R_CB, poses.t_CB, R_EC, t_EC, method);
    Eigen::Matrix3d R;
    Eigen::Vector3d t;
    cv::cv2eigen(R_EC, R);
    cv::cv2eigen(t_EC, t);
    if (!R.allFinite() || !t.allFinite()) continue;
    RigidTransform X_EC = RigidTransform::Identity();
    X_EC.linear() = Eigen::Quaterniond(R).normalized().toRotationMatrix();
    X_EC.translation() = t;
    std::vector<RigidTransform> X_WB_i;
    for (size_t i = 0; i < views.size(); ++i) {
      X_WB_i.push_back(views[i].X_WE * X_EC * poses.X_CB[i]);
    }
    const RigidTransform X_WB = MeanPose(X_WB_i);
    const double rms = Rms(ViewSquaredErrors(camera, views, p_B, X_EC, X_WB), n);
    if (rms < best_rms) {
      best_rms = rms;
      result->X_EC_closed_form = X_EC;
      result->closed_form_method = name;
      best_X_WB = X_WB;
    }
  }
  if (!std::isfinite(best_rms)) {
    return absl::FailedPreconditionError("every closed-form hand-eye solution failed");
  }
  result->closed_form_rms_px = best_rms;
  return best_X_WB;
}

// After step 3: residuals against the reported poses and against the corrected ones, and the
// size of the corrections. Returns the corrected views.
std::vector<HandEyeView> ReportResiduals(const geometry::PinholeCamera& camera,
                                         const std::vector<HandEyeView>& views,
                                         const std::vector<Eigen::Vector3d>& p_B,
                                         const Problem& solve, HandEyeResult* result) {
  const int n = static_cast<int>(p_B.size());
  const std::vector<double> sums =
      ViewSquaredErrors(camera, views, p_B, result->X_EC, result->X_WB);
  double total = 0;
  for (double s : sums) {
    result->view_rms_px.push_back(std::sqrt(s / n));
    total += s;
  }
  result->rms_px = std::sqrt(total / result->num_corners);
  std::vector<HandEyeView> corrected = views;
  double correction_rotation_sum = 0, correction_translation_sum = 0;
  for (size_t i = 0; i < views.size(); ++i) {
    const double* e = solve.ee[i].data();
    corrected[i].X_WE = views[i].X_WE * Perturbed(RigidTransform::Identity(), e);
    correction_rotation_sum += Eigen::Vector3d(e[0], e[1], e[2]).squaredNorm();
    correction_translation_sum += Eigen::Vector3d(e[3], e[4], e[5]).squaredNorm();
  }
  result->corrected_rms_px =
      Rms(ViewSquaredErrors(camera, corrected, p_B, result->X_EC, result->X_WB), n);
  result->pose_correction_rms_deg =
      std::sqrt(correction_rotation_sum / views.size()) * kDegPerRad;
  result->pose_correction_rms_mm = std::sqrt(correction_translation_sum / views.size()) * 1000;
  return corrected;
}

// X_EC's standard deviations from the covariance of the refined problem, scaled up by the
// observed corner noise where it exceeds options.corner_sigma_px; infinite when rank-deficient.
void EstimateUncertainty(const geometry::PinholeCamera& camera,
                         const std::vector<HandEyeView>& views,
                         const std::vector<HandEyeView>& corrected,
                         const std::vector<Eigen::Vector3d>& p_B, const HandEyeOptions& options,
                         Problem& solve, HandEyeResult* result) {
  const int n = static_cast<int>(p_B.size());
  ceres::Covariance::Options covariance_options;
  covariance_options.algorithm_type = ceres::DENSE_SVD;
  ceres::Covariance covariance(covariance_options);
  const std::vector<std::pair<const double*, const double*>> blocks = {
      {solve.ec.data(), solve.ec.data()}};
  if (!covariance.Compute(blocks, &solve.problem)) {
    // Rank-deficient despite the motion check: report the uncertainty as unbounded.
    result->rotation_std_deg.setConstant(std::numeric_limits<double>::infinity());
    result->translation_std_mm.setConstant(std::numeric_limits<double>::infinity());
    result->rotation_std_total_deg = result->translation_std_total_mm =
        std::numeric_limits<double>::infinity();
    return;
  }
  Eigen::Matrix<double, 6, 6, Eigen::RowMajor> cov;
  covariance.GetCovarianceBlock(solve.ec.data(), solve.ec.data(), cov.data());
  // Residuals are whitened by corner_sigma_px; scale by the observed noise when it is
  // larger (1.4826 x the median absolute corrected residual component is sigma for
  // Gaussian noise, robust to outliers).
  std::vector<double> abs_components;
  for (size_t i = 0; i < views.size(); ++i) {
    const RigidTransform X_CB_i =
        result->X_EC.inverse() * corrected[i].X_WE.inverse() * result->X_WB;
    for (int k = 0; k < n; ++k) {
      const Eigen::Vector2d r = camera.Project(X_CB_i * p_B[k]) - views[i].corners_px[k];
      abs_components.push_back(std::abs(r.x()));
      abs_components.push_back(std::abs(r.y()));
    }
  }
  std::nth_element(abs_components.begin(), abs_components.begin() + abs_components.size() / 2,
                   abs_components.end());
  const double sigma_px = 1.4826 * abs_components[abs_components.size() / 2];
  const double scale2 = std::max(1.0, std::pow(sigma_px / options.corner_sigma_px, 2));
  const Eigen::Matrix<double, 6, 1> std_dev = (scale2 * cov.diagonal()).cwiseSqrt();
  result->rotation_std_deg = std_dev.head<3>() * kDegPerRad;
  result->translation_std_mm = std_dev.tail<3>() * 1000.0;
  result->rotation_std_total_deg = result->rotation_std_deg.norm();
  result->translation_std_total_mm = result->translation_std_mm.norm();
}

}  // namespace

absl::StatusOr<HandEyeResult> SolveHandEye(const geometry::PinholeCamera& camera,
                                           const std::vector<HandEyeView>& views,
                                           const HandEyeOptions& options) {
  DON_RETURN_IF_ERROR(ValidateInput(views, options));
  const std::vector<Eigen::Vector3d> p_B = options.board.CornerPoints_B();
  HandEyeResult result;
  result.num_views = static_cast<int>(views.size());
  result.num_corners = options.board.num_corners() * result.num_views;
  try {
    // 1. Board in camera per view.
    DON_ASSIGN_OR_RETURN(const BoardPoses poses, BoardPosesInCamera(camera, views, p_B));
    // 2. Closed forms; keep the best by reprojection.
    DON_ASSIGN_OR_RETURN(const RigidTransform best_X_WB,
                         BestClosedForm(camera, views, p_B, poses, &result));
    // 3. Refinement; the covariance is then taken on the same problem at the optimum.
    Problem solve(views.size());
    BuildProblem(camera, views, p_B, result.X_EC_closed_form, best_X_WB, options, &solve);
    ceres::Solver::Options solver_options;
    solver_options.linear_solver_type = ceres::DENSE_QR;
    solver_options.max_num_iterations = options.max_iterations;
    solver_options.function_tolerance = 1e-12;
    solver_options.parameter_tolerance = 1e-12;
    solver_options.gradient_tolerance = 1e-14;
    ceres::Solver::Summary summary;
    ceres::Solve(solver_options, &solve.problem, &summary);
    if (!summary.IsSolutionUsable()) {
      return absl::FailedPreconditionError(
          absl::StrCat("hand-eye refinement failed: ", summary.BriefReport()));
    }
    result.iterations = static_cast<int>(summary.iterations.size());
    result.X_EC = Perturbed(result.X_EC_closed_form, solve.ec.data());
    result.X_WB = Perturbed(best_X_WB, solve.wb.data());
    const std::vector<HandEyeView> corrected =
        ReportResiduals(camera, views, p_B, solve, &result);
    EstimateUncertainty(camera, views, corrected, p_B, options, solve, &result);
  } catch (const cv::Exception& e) {
    return absl::InternalError(absl::StrCat("OpenCV failed in hand-eye calibration: ", e.what()));
  }
  return result;
}

}  // namespace don::calib
