#include "core/fusion/workspace.h"

#include <gtest/gtest.h>

#include "core/geometry/rigid_transform.h"

namespace don::fusion {
namespace {

TEST(GazePointTest, CamerasLookingAtOnePointFindIt) {
  const Eigen::Vector3d target(1.2, -0.4, 0.3);
  std::vector<geometry::RigidTransform> poses;
  for (int i = 0; i < 8; ++i) {
    const double azimuth = 0.4 * i, elevation = 0.6 + 0.05 * i;
    const Eigen::Vector3d eye =
        target + 0.7 * Eigen::Vector3d(std::cos(elevation) * std::cos(azimuth),
                                       std::cos(elevation) * std::sin(azimuth), std::sin(elevation));
    poses.push_back(geometry::LookAt(eye, target, Eigen::Vector3d::UnitZ()));
  }
  double rms = 1;
  auto gaze = EstimateGazePoint(poses, &rms);
  ASSERT_TRUE(gaze.ok()) << gaze.status();
  EXPECT_LT((*gaze - target).norm(), 1e-9);
  EXPECT_LT(rms, 1e-9);
}

TEST(GazePointTest, ParallelOrTooFewViewsAreNamed) {
  std::vector<geometry::RigidTransform> poses;
  EXPECT_EQ(EstimateGazePoint(poses).status().code(), absl::StatusCode::kFailedPrecondition);
  for (int i = 0; i < 5; ++i) {
    poses.push_back(geometry::LookAt(Eigen::Vector3d(0.1 * i, 0, 0.5),
                                     Eigen::Vector3d(0.1 * i, 0, 0), Eigen::Vector3d::UnitX()));
  }
  const absl::Status status = EstimateGazePoint(poses).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_NE(status.message().find("parallel"), std::string::npos) << status;
}

TEST(GazePointTest, APointBehindTheCamerasIsRefused) {
  // Axes that diverge: each camera looks away from the common point.
  std::vector<geometry::RigidTransform> poses;
  for (int i = 0; i < 6; ++i) {
    const double a = i * M_PI / 3;
    const Eigen::Vector3d eye(0.3 * std::cos(a), 0.3 * std::sin(a), 0.0);
    poses.push_back(geometry::LookAt(eye, 2.0 * eye, Eigen::Vector3d::UnitZ()));
  }
  const absl::Status status = EstimateGazePoint(poses).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kFailedPrecondition) << status;
}

}  // namespace
}  // namespace don::fusion
