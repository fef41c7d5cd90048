#include "core/robot/scan_trajectory.h"

#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

#include "core/scene/frame_selection.h"
#include "gtest/gtest.h"

namespace don::robot {
namespace {

TEST(ScanTrajectoryTest, LikeThePapersScan) {
  std::mt19937 rng(5);
  ScanTrajectoryOptions options;
  const auto trajectory = MakeScanTrajectory(options, &rng);
  ASSERT_EQ(trajectory.size(), 2100u);  // 70 s at 30 Hz
  std::vector<geometry::RigidTransform> poses;
  double min_height = 1e9, max_height = 0;
  for (const auto& pose : trajectory) {
    poses.push_back(pose.X_WC);
    // The camera gazes at the workspace: the target is near the optical axis.
    const Eigen::Vector3d p_C = pose.X_WC.inverse() * options.target_W;
    EXPECT_GT(p_C.z(), 0.3);
    EXPECT_LT(std::hypot(p_C.x(), p_C.y()) / p_C.z(), 0.15);
    min_height = std::min(min_height, pose.X_WC.translation().z());
    max_height = std::max(max_height, pose.X_WC.translation().z());
  }
  EXPECT_GT(max_height - min_height, 0.2);  // varied heights
  const auto kept = scene::SelectFramesByMotion(poses);
  EXPECT_GE(kept.size(), 250u);
  EXPECT_LE(kept.size(), 350u);
  EXPECT_EQ(trajectory[1].timestamp_ns - trajectory[0].timestamp_ns, 33333333);
}

}  // namespace
}  // namespace don::robot
