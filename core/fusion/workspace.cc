#include "core/fusion/workspace.h"

#include <cmath>

#include "Eigen/Dense"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"

namespace don::fusion {
namespace {

bool IsFinite(const Eigen::Vector3d& v) { return v.allFinite(); }

}  // namespace

std::string Workspace::Describe() const {
  std::string text = absl::StrFormat("centre (%.3f, %.3f, %.3f) m (%s), radius %.2f m",
                                     centre_W.x(), centre_W.y(), centre_W.z(),
                                     centre_estimated ? "the scan's gaze point" : "given",
                                     radius_m);
  if (up_W) {
    absl::StrAppend(&text, absl::StrFormat(", up (%.3f, %.3f, %.3f) given", up_W->x(), up_W->y(),
                                           up_W->z()));
  }
  return text;
}

absl::StatusOr<Eigen::Vector3d> EstimateGazePoint(const std::vector<geometry::RigidTransform>& X_WC,
                                                  double* rms_m) {
  if (X_WC.size() < 2) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "cannot estimate the scan's gaze point from %d camera pose(s); it needs 2 or more",
        X_WC.size()));
  }
  Eigen::Matrix3d A = Eigen::Matrix3d::Zero();
  Eigen::Vector3d b = Eigen::Vector3d::Zero();
  for (const geometry::RigidTransform& pose : X_WC) {
    const Eigen::Vector3d c = pose.translation();
    const Eigen::Vector3d a = pose.linear().col(2).normalized();
    const Eigen::Matrix3d P = Eigen::Matrix3d::Identity() - a * a.transpose();
    A += P;
    b += P * c;
  }
  // Eigenvalues of A / n lie in [0, 1]: the smallest is the spread of the axes' directions
  // around its eigenvector. Parallel axes give 0.
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> solver(A / X_WC.size());
  const double smallest = solver.eigenvalues().minCoeff();
  if (!(smallest > 1e-3)) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "cannot estimate the scan's gaze point: the optical axes of the %d camera poses are "
        "(nearly) parallel (spread %.2g); a scan must look at the object from several "
        "directions",
        X_WC.size(), smallest));
  }
  const Eigen::Vector3d g = A.ldlt().solve(b);
  double sum_sq = 0;
  int in_front = 0;
  for (const geometry::RigidTransform& pose : X_WC) {
    const Eigen::Vector3d a = pose.linear().col(2).normalized();
    const Eigen::Vector3d d = g - pose.translation();
    sum_sq += (d - a * a.dot(d)).squaredNorm();
    in_front += a.dot(d) > 0;
  }
  if (!IsFinite(g) || 2 * in_front <= static_cast<int>(X_WC.size())) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "cannot estimate the scan's gaze point: the point nearest to the optical axes lies "
        "behind %d of the %d cameras",
        X_WC.size() - in_front, X_WC.size()));
  }
  if (rms_m) *rms_m = std::sqrt(sum_sq / X_WC.size());
  return g;
}

absl::Status ValidateWorkspaceOptions(const WorkspaceOptions& options) {
  if (!(options.radius_m >= 0.05 && options.radius_m <= 5.0)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("workspace radius %g m is outside [0.05, 5] m", options.radius_m));
  }
  if (options.up_W && (!IsFinite(*options.up_W) || !(options.up_W->norm() > 1e-9))) {
    return absl::InvalidArgumentError(
        absl::StrFormat("up vector (%g, %g, %g) must be finite and non-zero", options.up_W->x(),
                        options.up_W->y(), options.up_W->z()));
  }
  if (options.centre_W && !IsFinite(*options.centre_W)) {
    return absl::InvalidArgumentError("workspace centre must be finite");
  }
  return absl::OkStatus();
}

absl::StatusOr<Workspace> ResolveWorkspace(const scene::SceneLog& log,
                                           const WorkspaceOptions& options) {
  const absl::Status valid = ValidateWorkspaceOptions(options);
  if (!valid.ok()) return valid;
  Workspace workspace;
  workspace.radius_m = options.radius_m;
  if (options.up_W) workspace.up_W = options.up_W->normalized();
  std::vector<geometry::RigidTransform> poses;
  for (const scene::FrameRecord& frame : log.frames()) {
    poses.push_back(frame.X_WC);
    workspace.camera_positions_W.push_back(frame.X_WC.translation());
    workspace.camera_axes_W.push_back(frame.X_WC.linear().col(2).normalized());
  }
  if (options.centre_W) {
    workspace.centre_W = *options.centre_W;
    return workspace;
  }
  absl::StatusOr<Eigen::Vector3d> gaze = EstimateGazePoint(poses, &workspace.gaze_rms_m);
  if (!gaze.ok()) {
    return absl::FailedPreconditionError(absl::StrCat(
        gaze.status().message(), "; give the workspace centre explicitly (don process "
        "--workspace-centre X,Y,Z; donctl scenes process --workspace-centre; "
        "ProcessSceneRequest.workspace_centre_w)"));
  }
  workspace.centre_W = *gaze;
  workspace.centre_estimated = true;
  return workspace;
}

}  // namespace don::fusion
