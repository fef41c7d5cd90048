#include "core/geometry/camera.h"

#include <cmath>

#include "core/geometry/rigid_transform.h"
#include "gtest/gtest.h"

namespace don::geometry {
namespace {

PinholeCamera MakeCamera(Distortion distortion = {}) {
  PinholeCamera::Options o;
  o.fx = 533.64;
  o.fy = 534.78;
  o.cx = 319.41;
  o.cy = 236.44;
  o.width = 640;
  o.height = 480;
  o.distortion = distortion;
  return PinholeCamera::Create(o).value();
}

TEST(PinholeCameraTest, ProjectsKnownPointByHand) {
  const PinholeCamera camera = MakeCamera();
  // p = (0.1, -0.05, 1.0): u = fx * 0.1 + cx, v = fy * -0.05 + cy.
  const Eigen::Vector2d uv = camera.Project({0.1, -0.05, 1.0});
  EXPECT_NEAR(uv.x(), 533.64 * 0.1 + 319.41, 1e-9);
  EXPECT_NEAR(uv.y(), 534.78 * -0.05 + 236.44, 1e-9);
}

TEST(PinholeCameraTest, BackProjectInvertsProjectWithDistortion) {
  // The real Carmine distortion of the DON sample log.
  const PinholeCamera camera =
      MakeCamera({0.0503, -0.2755, 0.00037, 0.00032, 0.2979});
  for (double x : {-0.5, -0.1, 0.0, 0.3, 0.55}) {
    for (double y : {-0.4, 0.0, 0.2, 0.4}) {
      const Eigen::Vector3d p_C(x * 1.3, y * 1.3, 1.3);
      const Eigen::Vector2d uv = camera.Project(p_C);
      const Eigen::Vector3d back = camera.BackProject(uv, 1.3);
      EXPECT_LT((back - p_C).norm(), 1e-7) << x << " " << y;
    }
  }
}

TEST(PinholeCameraTest, DistortionMatchesFormula) {
  const Distortion d{0.1, -0.2, 0.001, 0.002, 0.05};
  const PinholeCamera camera = MakeCamera(d);
  const double x = 0.2, y = -0.1, r2 = x * x + y * y;
  const double radial = 1 + d.k1 * r2 + d.k2 * r2 * r2 + d.k3 * r2 * r2 * r2;
  const double xd = x * radial + 2 * d.p1 * x * y + d.p2 * (r2 + 2 * x * x);
  const double yd = y * radial + d.p1 * (r2 + 2 * y * y) + 2 * d.p2 * x * y;
  const Eigen::Vector2d uv = camera.Project({x, y, 1.0});
  EXPECT_NEAR(uv.x(), camera.fx() * xd + camera.cx(), 1e-9);
  EXPECT_NEAR(uv.y(), camera.fy() * yd + camera.cy(), 1e-9);
}

TEST(PinholeCameraTest, RejectsBadIntrinsics) {
  PinholeCamera::Options o;
  o.fx = 0;
  o.fy = 500;
  o.width = 640;
  o.height = 480;
  auto camera = PinholeCamera::Create(o);
  ASSERT_FALSE(camera.ok());
  EXPECT_EQ(camera.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(camera.status().message().find("fx=0"), std::string::npos);
  o.fx = 500;
  o.width = -1;
  EXPECT_FALSE(PinholeCamera::Create(o).ok());
}

TEST(PinholeCameraTest, ScaledKeepsPixelCentres) {
  const PinholeCamera camera = PinholeCamera::Carmine();
  const PinholeCamera half = camera.Scaled(0.5);
  EXPECT_EQ(half.width(), 320);
  EXPECT_EQ(half.height(), 240);
  const Eigen::Vector3d p_C(0.05, 0.02, 0.8);
  const Eigen::Vector2d full_uv = camera.Project(p_C);
  const Eigen::Vector2d half_uv = half.Project(p_C);
  EXPECT_NEAR(half_uv.x(), (full_uv.x() + 0.5) * 0.5 - 0.5, 1e-9);
  EXPECT_NEAR(half_uv.y(), (full_uv.y() + 0.5) * 0.5 - 0.5, 1e-9);
}

TEST(RigidTransformTest, QuaternionRoundTripAndOrder) {
  // 90 degrees about z: (w, x, y, z) = (cos 45, 0, 0, sin 45).
  const double s = std::sqrt(0.5);
  const RigidTransform X_AB = FromQuaternionTranslation({s, 0, 0, s}, {1, 2, 3});
  const Eigen::Vector3d p_A = X_AB * Eigen::Vector3d(1, 0, 0);
  EXPECT_LT((p_A - Eigen::Vector3d(1, 3, 3)).norm(), 1e-12);
  const auto q = QuaternionWxyz(X_AB);
  EXPECT_NEAR(q[0], s, 1e-12);
  EXPECT_NEAR(q[3], s, 1e-12);
  // A negated quaternion is the same rotation and comes back with w >= 0.
  const auto q2 = QuaternionWxyz(FromQuaternionTranslation({-s, 0, 0, -s}, {0, 0, 0}));
  EXPECT_NEAR(q2[0], s, 1e-12);
}

TEST(RigidTransformTest, MotionMeasures) {
  const RigidTransform X_WA = RigidTransform::Identity();
  RigidTransform X_WB = RigidTransform::Identity();
  X_WB.rotate(Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitX()));
  X_WB.translation() = Eigen::Vector3d(0.03, 0.04, 0);
  EXPECT_NEAR(RotationAngleBetween(X_WA, X_WB), 0.3, 1e-12);
  EXPECT_NEAR(TranslationBetween(X_WA, X_WB), 0.05, 1e-12);
}

TEST(RigidTransformTest, LookAtPutsTargetOnOpticalAxisWithUpUp) {
  const Eigen::Vector3d eye(0.5, 0.0, 0.6), target(0, 0, 0);
  const RigidTransform X_WC = LookAt(eye, target);
  const Eigen::Vector3d p_C = X_WC.inverse() * target;
  EXPECT_NEAR(p_C.x(), 0, 1e-12);
  EXPECT_NEAR(p_C.y(), 0, 1e-12);
  EXPECT_NEAR(p_C.z(), eye.norm(), 1e-12);
  // A point above the target appears higher in the image (smaller v, i.e. negative y in C).
  const Eigen::Vector3d above_C = X_WC.inverse() * Eigen::Vector3d(0, 0, 0.1);
  EXPECT_LT(above_C.y(), 0);
  EXPECT_NEAR(X_WC.linear().determinant(), 1.0, 1e-12);
}

}  // namespace
}  // namespace don::geometry
