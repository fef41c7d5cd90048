#include "core/calib/hand_eye.h"

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <random>

#include "core/geometry/rigid_transform.h"
#include "gtest/gtest.h"

namespace don::calib {
namespace {

using geometry::RigidTransform;

constexpr double kDeg = M_PI / 180.0;

RigidTransform Pose(const Eigen::Vector3d& rotation_vector, const Eigen::Vector3d& p) {
  RigidTransform X = RigidTransform::Identity();
  if (rotation_vector.norm() > 0)
    X.linear() =
        Eigen::AngleAxisd(rotation_vector.norm(), rotation_vector.normalized()).toRotationMatrix();
  X.translation() = p;
  return X;
}

// A synthetic rig: board flat on the table (z_B down), camera 10 cm ahead of the flange.
struct Rig {
  geometry::PinholeCamera camera = geometry::PinholeCamera::Carmine();
  ChessboardGeometry board;
  RigidTransform X_EC = Pose(Eigen::Vector3d(0.02, -0.01, 0.015), Eigen::Vector3d(0.01, 0.05, 0.1));
  RigidTransform X_WB = Pose(Eigen::Vector3d(M_PI, 0, 0), Eigen::Vector3d(0.48, 0.08, 0.0));

  // The view from a camera at `eye` looking at the board centre (exact corners).
  HandEyeView View(const Eigen::Vector3d& eye, double roll_rad) const {
    const Eigen::Vector3d centre = X_WB * Eigen::Vector3d(0.12, 0.075, 0);
    const RigidTransform X_WC = geometry::LookAt(eye, centre, Eigen::Vector3d::UnitY(), roll_rad);
    HandEyeView view;
    view.X_WE = X_WC * X_EC.inverse();
    for (const Eigen::Vector3d& p_B : board.CornerPoints_B())
      view.corners_px.push_back(camera.Project(X_WC.inverse() * X_WB * p_B));
    return view;
  }
};

std::vector<HandEyeView> GeneralViews(const Rig& rig, int count) {
  std::vector<HandEyeView> views;
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> unit(-1, 1);
  for (int i = 0; i < count; ++i) {
    const Eigen::Vector3d eye(0.6 + 0.35 * unit(rng), 0.35 * unit(rng), 0.45 + 0.1 * unit(rng));
    views.push_back(rig.View(eye, 0.5 * unit(rng)));
  }
  return views;
}

TEST(HandEyeTest, ExactDataRecoversTheTruth) {
  const Rig rig;
  const absl::StatusOr<HandEyeResult> result = SolveHandEye(rig.camera, GeneralViews(rig, 8));
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_LT(geometry::RotationAngleBetween(result->X_EC, rig.X_EC), 1e-6);
  EXPECT_LT(geometry::TranslationBetween(result->X_EC, rig.X_EC), 1e-6);
  EXPECT_LT(geometry::RotationAngleBetween(result->X_WB, rig.X_WB), 1e-6);
  EXPECT_LT(geometry::TranslationBetween(result->X_WB, rig.X_WB), 1e-6);
  EXPECT_LT(result->rms_px, 1e-5);
  EXPECT_LT(result->closed_form_rms_px, 1e-2);
  EXPECT_EQ(result->view_rms_px.size(), 8u);
  EXPECT_EQ(result->num_corners, 8 * 54);
}

TEST(HandEyeTest, OutlierCornersAreDownWeightedAndUncertaintyIsReported) {
  const Rig rig;
  std::vector<HandEyeView> views = GeneralViews(rig, 10);
  std::mt19937 rng(3);
  std::normal_distribution<double> noise(0, 0.3);
  for (HandEyeView& view : views)
    for (Eigen::Vector2d& c : view.corners_px) c += Eigen::Vector2d(noise(rng), noise(rng));
  HandEyeOptions options;  // the poses are exact here
  options.pose_sigma_translation_m = 0;
  options.pose_sigma_rotation_deg = 0;
  const absl::StatusOr<HandEyeResult> clean = SolveHandEye(rig.camera, views, options);
  ASSERT_TRUE(clean.ok()) << clean.status();
  views[2].corners_px[5] += Eigen::Vector2d(25, -18);  // two gross outliers
  views[6].corners_px[40] += Eigen::Vector2d(-30, 12);
  const absl::StatusOr<HandEyeResult> result = SolveHandEye(rig.camera, views, options);
  ASSERT_TRUE(result.ok()) << result.status();
  const double rotation_deg = geometry::RotationAngleBetween(result->X_EC, rig.X_EC) / kDeg;
  const double translation_mm = geometry::TranslationBetween(result->X_EC, rig.X_EC) * 1000;
  EXPECT_LT(rotation_deg, 0.15);
  EXPECT_LT(translation_mm, 1.0);
  // The robust loss keeps the outliers from moving the solution.
  EXPECT_LT(geometry::RotationAngleBetween(result->X_EC, clean->X_EC) / kDeg, 0.01);
  EXPECT_LT(geometry::TranslationBetween(result->X_EC, clean->X_EC) * 1000, 0.1);
  EXPECT_NEAR(result->rotation_std_total_deg, clean->rotation_std_total_deg,
              0.2 * clean->rotation_std_total_deg);
  // The error is of the order of the reported uncertainty, which is small but not zero.
  EXPECT_GT(result->rotation_std_total_deg, 1e-4);
  EXPECT_LT(result->rotation_std_total_deg, 0.05);
  EXPECT_GT(result->translation_std_total_mm, 1e-3);
  EXPECT_LT(result->translation_std_total_mm, 1.0);
  EXPECT_LT(rotation_deg, 5 * result->rotation_std_total_deg);
  EXPECT_LT(translation_mm, 5 * result->translation_std_total_mm);
}

TEST(HandEyeTest, TooFewViewsIsInvalidArgument) {
  const Rig rig;
  const absl::StatusOr<HandEyeResult> result = SolveHandEye(rig.camera, GeneralViews(rig, 2));
  ASSERT_FALSE(result.ok());
  EXPECT_EQ(result.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(result.status().message().find("2 views"), std::string::npos) << result.status();
}

TEST(HandEyeTest, WrongCornerCountIsInvalidArgument) {
  const Rig rig;
  std::vector<HandEyeView> views = GeneralViews(rig, 5);
  views[1].name = "view1";
  views[1].corners_px.pop_back();
  const absl::StatusOr<HandEyeResult> result = SolveHandEye(rig.camera, views);
  ASSERT_FALSE(result.ok());
  EXPECT_EQ(result.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(result.status().message().find("view1"), std::string::npos) << result.status();
}

TEST(HandEyeTest, PureTranslationIsDegenerate) {
  const Rig rig;
  std::vector<HandEyeView> views;
  const HandEyeView first = rig.View(Eigen::Vector3d(0.6, 0.0, 0.5), 0.0);
  for (int i = 0; i < 6; ++i) {
    // Same orientation, translated end effector.
    RigidTransform X_WE = first.X_WE;
    X_WE.translation() += Eigen::Vector3d(0.03 * (i % 3), 0.02 * (i / 3), 0.01 * i);
    const RigidTransform X_WC = X_WE * rig.X_EC;
    HandEyeView view;
    view.X_WE = X_WE;
    for (const Eigen::Vector3d& p_B : rig.board.CornerPoints_B())
      view.corners_px.push_back(rig.camera.Project(X_WC.inverse() * rig.X_WB * p_B));
    views.push_back(view);
  }
  const absl::StatusOr<HandEyeResult> result = SolveHandEye(rig.camera, views);
  ASSERT_FALSE(result.ok());
  EXPECT_EQ(result.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(result.status().message().find("pure translation"), std::string::npos)
      << result.status();
}

TEST(HandEyeTest, RotationAboutOneAxisIsDegenerate) {
  const Rig rig;
  std::vector<HandEyeView> views;
  const HandEyeView first = rig.View(Eigen::Vector3d(0.6, 0.0, 0.5), 0.0);
  for (int i = 0; i < 6; ++i) {
    // The end effector turns about its own z axis only.
    RigidTransform X_WE =
        first.X_WE * Pose(Eigen::Vector3d(0, 0, 0.15 * i), Eigen::Vector3d::Zero());
    const RigidTransform X_WC = X_WE * rig.X_EC;
    HandEyeView view;
    view.X_WE = X_WE;
    for (const Eigen::Vector3d& p_B : rig.board.CornerPoints_B())
      view.corners_px.push_back(rig.camera.Project(X_WC.inverse() * rig.X_WB * p_B));
    views.push_back(view);
  }
  const absl::StatusOr<HandEyeResult> result = SolveHandEye(rig.camera, views);
  ASSERT_FALSE(result.ok());
  EXPECT_EQ(result.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(result.status().message().find("one axis"), std::string::npos) << result.status();
}

}  // namespace
}  // namespace don::calib
