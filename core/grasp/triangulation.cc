#include "core/grasp/triangulation.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>

#include "Eigen/Eigenvalues"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "ceres/ceres.h"

namespace don::grasp {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

// Reprojection residual of p_W in one view (see triangulation.h).
struct ReprojectionCost {
  ReprojectionCost(const Eigen::Matrix3d& R_CW, const Eigen::Vector3d& p_CW,
                   const Eigen::Vector2d& xy_observed, double fx, double fy, double inverse_sigma)
      : R_CW(R_CW),
        p_CW(p_CW),
        xy_observed(xy_observed),
        fx(fx),
        fy(fy),
        inverse_sigma(inverse_sigma) {}

  template <typename T>
  bool operator()(const T* p_W, T* residual) const {
    const Eigen::Matrix<T, 3, 1> p_C =
        R_CW.cast<T>() * Eigen::Map<const Eigen::Matrix<T, 3, 1>>(p_W) + p_CW.cast<T>();
    if (!(p_C.z() > T(1e-6))) return false;  // behind the camera: not a valid evaluation
    residual[0] = T(fx * inverse_sigma) * (p_C.x() / p_C.z() - T(xy_observed.x()));
    residual[1] = T(fy * inverse_sigma) * (p_C.y() / p_C.z() - T(xy_observed.y()));
    return true;
  }

  static ceres::CostFunction* Create(const Eigen::Matrix3d& R_CW, const Eigen::Vector3d& p_CW,
                                     const Eigen::Vector2d& xy_observed, double fx, double fy,
                                     double inverse_sigma) {
    return new ceres::AutoDiffCostFunction<ReprojectionCost, 2, 3>(
        new ReprojectionCost(R_CW, p_CW, xy_observed, fx, fy, inverse_sigma));
  }

  Eigen::Matrix3d R_CW;
  Eigen::Vector3d p_CW;
  Eigen::Vector2d xy_observed;
  double fx, fy, inverse_sigma;
};

// Depth residual along the optical axis: (p_C.z - z_observed) / sigma.
struct DepthCost {
  DepthCost(const Eigen::Vector3d& z_row_CW, double z_offset, double z_observed,
            double inverse_sigma)
      : z_row_CW(z_row_CW),
        z_offset(z_offset),
        z_observed(z_observed),
        inverse_sigma(inverse_sigma) {}

  template <typename T>
  bool operator()(const T* p_W, T* residual) const {
    const T z = T(z_row_CW.x()) * p_W[0] + T(z_row_CW.y()) * p_W[1] + T(z_row_CW.z()) * p_W[2] +
                T(z_offset);
    residual[0] = T(inverse_sigma) * (z - T(z_observed));
    return true;
  }

  static ceres::CostFunction* Create(const Eigen::Vector3d& z_row_CW, double z_offset,
                                     double z_observed, double inverse_sigma) {
    return new ceres::AutoDiffCostFunction<DepthCost, 1, 3>(
        new DepthCost(z_row_CW, z_offset, z_observed, inverse_sigma));
  }

  Eigen::Vector3d z_row_CW;
  double z_offset, z_observed, inverse_sigma;
};

// Per-view data precomputed once.
struct PreparedView {
  geometry::RigidTransform X_CW;
  Eigen::Vector2d xy;        // undistorted normalised observation
  Eigen::Vector3d ray_W;     // unit ray direction in W
  Eigen::Vector3d origin_W;  // camera centre in W
  double fx, fy;
  bool has_depth;
  double z_observed;  // depth point's z in C
};

struct ViewErrors {
  double reprojection_px;
  double depth_m;  // NaN without depth
};

ViewErrors ErrorsAt(const PreparedView& view, const Eigen::Vector3d& p_W) {
  const Eigen::Vector3d p_C = view.X_CW * p_W;
  ViewErrors errors;
  if (p_C.z() <= 1e-6) {
    errors.reprojection_px = kInf;
  } else {
    const Eigen::Vector2d xy = p_C.head<2>() / p_C.z();
    errors.reprojection_px =
        std::hypot(view.fx * (xy.x() - view.xy.x()), view.fy * (xy.y() - view.xy.y()));
  }
  errors.depth_m = view.has_depth ? std::abs(p_C.z() - view.z_observed)
                                  : std::numeric_limits<double>::quiet_NaN();
  return errors;
}

bool IsInlier(const ViewErrors& errors, const TriangulationOptions& options) {
  if (!(errors.reprojection_px <= options.max_reprojection_px)) return false;
  return std::isnan(errors.depth_m) || errors.depth_m <= options.max_depth_error_m;
}

// Whether a set of views fixes a point: some view has depth, or two rays meet at an angle.
bool Observable(const std::vector<PreparedView>& views, const std::vector<int>& subset,
                double min_ray_angle_rad) {
  for (int i : subset) {
    if (views[i].has_depth) return true;
  }
  for (size_t a = 0; a < subset.size(); ++a) {
    for (size_t b = a + 1; b < subset.size(); ++b) {
      const double cos_angle = views[subset[a]].ray_W.dot(views[subset[b]].ray_W);
      if (std::acos(std::clamp(cos_angle, -1.0, 1.0)) >= min_ray_angle_rad) return true;
    }
  }
  return false;
}

// Midpoint of the closest approach of two rays; false when (near) parallel.
bool RayMidpoint(const PreparedView& a, const PreparedView& b, Eigen::Vector3d* midpoint) {
  const Eigen::Vector3d w = a.origin_W - b.origin_W;
  const double d_ab = a.ray_W.dot(b.ray_W);
  const double denominator = 1.0 - d_ab * d_ab;
  if (denominator < 1e-9) return false;
  const double s = (d_ab * b.ray_W.dot(w) - a.ray_W.dot(w)) / denominator;
  const double t = (b.ray_W.dot(w) - d_ab * a.ray_W.dot(w)) / denominator;
  if (s <= 0 || t <= 0) return false;
  *midpoint = 0.5 * ((a.origin_W + s * a.ray_W) + (b.origin_W + t * b.ray_W));
  return true;
}

std::vector<int> InliersAt(const std::vector<PreparedView>& views, const Eigen::Vector3d& p_W,
                           const TriangulationOptions& options, double* truncated_cost) {
  std::vector<int> inliers;
  double cost = 0;
  for (int i = 0; i < static_cast<int>(views.size()); ++i) {
    const ViewErrors errors = ErrorsAt(views[i], p_W);
    const bool inlier = IsInlier(errors, options);
    if (inlier) inliers.push_back(i);
    const double r = std::min(errors.reprojection_px / options.max_reprojection_px, 1.0);
    const double d = std::isnan(errors.depth_m)
                         ? 0.0
                         : std::min(errors.depth_m / options.max_depth_error_m, 1.0);
    cost += inlier ? r * r + d * d : 2.0;
  }
  if (truncated_cost) *truncated_cost = cost;
  return inliers;
}

ceres::LossFunction* MakeLoss(const TriangulationOptions& options) {
  if (options.loss == TriangulationOptions::Loss::kHuber) {
    return new ceres::HuberLoss(options.loss_scale);
  }
  return new ceres::CauchyLoss(options.loss_scale);
}

void AddResiduals(const PreparedView& view, const TriangulationOptions& options, double* p_W,
                  ceres::Problem* problem) {
  // Cauchy's a is a scale on the residual norm; Ceres' loss takes the squared norm, and the
  // classes take `a` (not a^2), so the scale is in sigmas as documented.
  problem->AddResidualBlock(
      ReprojectionCost::Create(view.X_CW.linear(), view.X_CW.translation(), view.xy, view.fx,
                               view.fy, 1.0 / options.pixel_sigma_px),
      MakeLoss(options), p_W);
  if (view.has_depth) {
    problem->AddResidualBlock(
        DepthCost::Create(view.X_CW.linear().row(2).transpose(), view.X_CW.translation().z(),
                          view.z_observed, 1.0 / options.depth_sigma_m),
        MakeLoss(options), p_W);
  }
}

std::string IndexList(const std::vector<int>& indices) {
  return absl::StrCat("[", absl::StrJoin(indices, ", "), "]");
}

}  // namespace

absl::StatusOr<TriangulatedPoint> Triangulate(const std::vector<TriangulationView>& views,
                                              const TriangulationOptions& options) {
  if (views.empty()) return absl::InvalidArgumentError("triangulation needs at least one view");
  if (!(options.pixel_sigma_px > 0) || !(options.depth_sigma_m > 0) || !(options.loss_scale > 0) ||
      !(options.max_reprojection_px > 0) || !(options.max_depth_error_m > 0)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "triangulation sigmas, loss scale and thresholds must be > 0 (pixel_sigma_px %g, "
        "depth_sigma_m %g, loss_scale %g, max_reprojection_px %g, max_depth_error_m %g)",
        options.pixel_sigma_px, options.depth_sigma_m, options.loss_scale,
        options.max_reprojection_px, options.max_depth_error_m));
  }
  std::vector<PreparedView> prepared;
  prepared.reserve(views.size());
  for (size_t i = 0; i < views.size(); ++i) {
    const TriangulationView& view = views[i];
    if (!view.X_WC.matrix().allFinite() || !view.uv.allFinite() ||
        (view.p_W_depth && !view.p_W_depth->allFinite())) {
      return absl::InvalidArgumentError(absl::StrFormat("view %d has non-finite input", i));
    }
    if (!view.camera.Contains(view.uv)) {
      return absl::InvalidArgumentError(
          absl::StrFormat("view %d: pixel (%.1f, %.1f) outside %dx%d image", i, view.uv.x(),
                          view.uv.y(), view.camera.width(), view.camera.height()));
    }
    PreparedView p;
    p.X_CW = view.X_WC.inverse();
    const Eigen::Vector3d ray_C = view.camera.Ray(view.uv);
    p.xy = ray_C.head<2>();
    p.ray_W = (view.X_WC.linear() * ray_C).normalized();
    p.origin_W = view.X_WC.translation();
    p.fx = view.camera.fx();
    p.fy = view.camera.fy();
    p.has_depth = view.p_W_depth.has_value();
    p.z_observed = p.has_depth ? (p.X_CW * *view.p_W_depth).z() : 0.0;
    if (p.has_depth && p.z_observed <= 0) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "view %d: its depth point is behind the camera (z %.3f m)", i, p.z_observed));
    }
    prepared.push_back(p);
  }
  std::vector<int> all(views.size());
  for (size_t i = 0; i < views.size(); ++i) all[i] = static_cast<int>(i);
  const double min_ray_angle_rad = options.min_ray_angle_deg * M_PI / 180.0;
  if (!Observable(prepared, all, min_ray_angle_rad)) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "point unobservable: %d view(s) without depth%s; the distance along the ray is free "
        "(need a depth point or two views whose rays meet at >= %.1f degrees)",
        views.size(), views.size() > 1 ? " and near-parallel rays" : "",
        options.min_ray_angle_deg));
  }

  // 1. Hypotheses.
  std::vector<Eigen::Vector3d> hypotheses;
  for (size_t i = 0; i < views.size(); ++i) {
    if (views[i].p_W_depth) hypotheses.push_back(*views[i].p_W_depth);
  }
  for (size_t a = 0; a < prepared.size(); ++a) {
    for (size_t b = a + 1; b < prepared.size(); ++b) {
      const double cos_angle = prepared[a].ray_W.dot(prepared[b].ray_W);
      if (std::acos(std::clamp(cos_angle, -1.0, 1.0)) < min_ray_angle_rad) continue;
      Eigen::Vector3d midpoint;
      if (RayMidpoint(prepared[a], prepared[b], &midpoint)) hypotheses.push_back(midpoint);
    }
  }
  Eigen::Vector3d best = Eigen::Vector3d::Zero();
  std::vector<int> inliers;
  double best_cost = kInf;
  for (const Eigen::Vector3d& hypothesis : hypotheses) {
    double cost = 0;
    std::vector<int> explained = InliersAt(prepared, hypothesis, options, &cost);
    if (explained.size() > inliers.size() ||
        (explained.size() == inliers.size() && cost < best_cost)) {
      inliers = std::move(explained);
      best = hypothesis;
      best_cost = cost;
    }
  }
  if (inliers.empty() || !Observable(prepared, inliers, min_ray_angle_rad)) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "no consistent point: no hypothesis from %d views explains an observable set of views "
        "within %.1f px and %.3f m",
        views.size(), options.max_reprojection_px, options.max_depth_error_m));
  }

  // 2. Refine and re-classify.
  double p_W[3] = {best.x(), best.y(), best.z()};
  for (int round = 0; round < options.max_rounds; ++round) {
    ceres::Problem problem;
    for (int i : inliers) AddResiduals(prepared[i], options, p_W, &problem);
    ceres::Solver::Options solver_options;
    solver_options.linear_solver_type = ceres::DENSE_QR;
    solver_options.max_num_iterations = 50;
    solver_options.num_threads = 1;
    ceres::Solver::Summary summary;
    const double start[3] = {p_W[0], p_W[1], p_W[2]};
    ceres::Solve(solver_options, &problem, &summary);
    if (!summary.IsSolutionUsable()) {
      std::copy(start, start + 3, p_W);
      break;
    }
    std::vector<int> next =
        InliersAt(prepared, Eigen::Vector3d(p_W[0], p_W[1], p_W[2]), options, nullptr);
    if (next == inliers) break;
    if (next.empty() || !Observable(prepared, next, min_ray_angle_rad)) break;  // keep the last
    inliers = std::move(next);
  }

  TriangulatedPoint result;
  result.p_W = Eigen::Vector3d(p_W[0], p_W[1], p_W[2]);
  std::vector<bool> is_inlier(views.size(), false);
  for (int i : inliers) is_inlier[i] = true;
  for (size_t i = 0; i < views.size(); ++i) {
    const ViewErrors errors = ErrorsAt(prepared[i], result.p_W);
    result.reprojection_error_px.push_back(errors.reprojection_px);
    result.depth_error_m.push_back(errors.depth_m);
    (is_inlier[i] ? result.inlier_views : result.outlier_views).push_back(static_cast<int>(i));
  }

  // 3. Uncertainty over the final inliers.
  ceres::Problem problem;
  for (int i : inliers) AddResiduals(prepared[i], options, p_W, &problem);
  ceres::Covariance::Options covariance_options;
  covariance_options.algorithm_type = ceres::DENSE_SVD;
  covariance_options.null_space_rank = -1;  // pseudo-inverse; rank checked below
  ceres::Covariance covariance(covariance_options);
  std::vector<std::pair<const double*, const double*>> blocks = {{p_W, p_W}};
  if (!covariance.Compute(blocks, &problem)) {
    return absl::FailedPreconditionError(
        absl::StrFormat("point unobservable from inlier views %s: the covariance is singular",
                        IndexList(result.inlier_views)));
  }
  double c[9];
  covariance.GetCovarianceBlock(p_W, p_W, c);
  result.covariance_W = Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(c);
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eigen(result.covariance_W);
  const double largest = eigen.eigenvalues().maxCoeff();
  const double smallest = eigen.eigenvalues().minCoeff();
  result.std_dev_m = std::sqrt(std::max(largest, 0.0));
  if (!(smallest > 1e-12 * largest) || !(result.std_dev_m <= options.max_std_dev_m)) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "point too uncertain from inlier views %s: std dev %.3f m > %.3f m (near-parallel rays?)",
        IndexList(result.inlier_views), result.std_dev_m, options.max_std_dev_m));
  }
  return result;
}

}  // namespace don::grasp
