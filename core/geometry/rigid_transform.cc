#include "core/geometry/rigid_transform.h"

#include <algorithm>
#include <cmath>

#include "core/common/status_macros.h"

namespace don::geometry {

RigidTransform FromQuaternionTranslation(const std::array<double, 4>& q,
                                         const Eigen::Vector3d& translation_m) {
  Eigen::Quaterniond quaternion(q[0], q[1], q[2], q[3]);
  DON_CHECK(quaternion.norm() > 1e-12);
  quaternion.normalize();
  RigidTransform X = RigidTransform::Identity();
  X.linear() = quaternion.toRotationMatrix();
  X.translation() = translation_m;
  return X;
}

std::array<double, 4> QuaternionWxyz(const RigidTransform& X_AB) {
  Eigen::Quaterniond q(X_AB.linear());
  q.normalize();
  if (q.w() < 0) q.coeffs() *= -1.0;
  return {q.w(), q.x(), q.y(), q.z()};
}

double RotationAngleBetween(const RigidTransform& X_WA, const RigidTransform& X_WB) {
  const Eigen::Matrix3d R_AB = X_WA.linear().transpose() * X_WB.linear();
  const double cos_angle = std::clamp((R_AB.trace() - 1.0) / 2.0, -1.0, 1.0);
  return std::acos(cos_angle);
}

double TranslationBetween(const RigidTransform& X_WA, const RigidTransform& X_WB) {
  return (X_WA.translation() - X_WB.translation()).norm();
}

RigidTransform LookAt(const Eigen::Vector3d& p_WEye, const Eigen::Vector3d& p_WTarget,
                      const Eigen::Vector3d& up_W, double roll_rad) {
  const Eigen::Vector3d z_W = (p_WTarget - p_WEye).normalized();  // optical axis
  Eigen::Vector3d x_W = z_W.cross(up_W);                          // image right
  if (x_W.norm() < 1e-9) {
    // Looking along `up`: any right vector perpendicular to the axis will do.
    x_W = z_W.unitOrthogonal();
  }
  x_W.normalize();
  const Eigen::Vector3d y_W = z_W.cross(x_W);  // image down
  Eigen::Matrix3d R_WC;
  R_WC.col(0) = x_W;
  R_WC.col(1) = y_W;
  R_WC.col(2) = z_W;
  R_WC = R_WC * Eigen::AngleAxisd(roll_rad, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  RigidTransform X_WC = RigidTransform::Identity();
  X_WC.linear() = R_WC;
  X_WC.translation() = p_WEye;
  return X_WC;
}

}  // namespace don::geometry
