#include "core/sim_robot/sim_robot.h"

#include <cmath>
#include <filesystem>

#include "core/robot/scan.h"
#include "core/scene/scene_log.h"
#include "gtest/gtest.h"
#include "tests/common/test_meshes.h"

namespace don::robot {
namespace {

using don::testing::MakeCylinder;

// The test cylinder at the workspace centre, and a robot with a small camera and `options`.
absl::StatusOr<std::unique_ptr<SimRobot>> CreateRobot(Eigen::Vector3d* object_W,
                                                      SimRobotOptions options = {}) {
  auto world = sim::SimWorld::Create().value();
  geometry::RigidTransform X_WO = geometry::RigidTransform::Identity();
  X_WO.translation() = world->workspace_centre_W();
  *object_W = X_WO.translation();
  EXPECT_TRUE(world->AddObject(MakeCylinder(), X_WO).ok());
  EXPECT_TRUE(world->Commit().ok());
  options.camera = geometry::PinholeCamera::Carmine().Scaled(0.25);
  return SimRobot::Create(std::move(world), options);
}

std::unique_ptr<SimRobot> MakeRobot(Eigen::Vector3d* object_W) {
  return CreateRobot(object_W).value();
}

// Gripper pose: approach straight down (z_G = -z_W), fingers closing along y_W.
geometry::RigidTransform TopDownGrasp(const Eigen::Vector3d& p_WG) {
  geometry::RigidTransform X_WG = geometry::RigidTransform::Identity();
  X_WG.linear() << 1, 0, 0, 0, -1, 0, 0, 0, -1;  // x_G = x_W, y_G = -y_W, z_G = -z_W
  X_WG.translation() = p_WG;
  return X_WG;
}

TEST(SimRobotTest, CaptureSeesTheObjectAtTheReportedPose) {
  Eigen::Vector3d object_W;
  auto robot = MakeRobot(&object_W);
  const Eigen::Vector3d top_W = object_W + Eigen::Vector3d(0, 0, 0.08);
  const auto X_WC = geometry::LookAt(top_W + Eigen::Vector3d(-0.3, 0.0, 0.4), top_W);
  ASSERT_TRUE(robot->MoveCamera(X_WC).ok());
  auto frame = robot->Capture();
  ASSERT_TRUE(frame.ok()) << frame.status();
  EXPECT_TRUE(frame->X_WC.isApprox(X_WC, 1e-9));
  EXPECT_EQ(frame->rgb.type(), CV_8UC3);
  EXPECT_EQ(frame->depth_mm.type(), CV_16UC1);
  // The top centre projects to the image centre; depth there ~ 0.5 m (sensor noise aside).
  const auto camera = robot->camera();
  const Eigen::Vector2d uv = camera.Project(X_WC.inverse() * top_W);
  const int u = static_cast<int>(std::lround(uv.x())), v = static_cast<int>(std::lround(uv.y()));
  EXPECT_EQ(robot->last_ground_truth().instance.at<uint16_t>(v, u), 1);
  const double expected_mm = (X_WC.inverse() * top_W).z() * 1000.0;
  EXPECT_NEAR(frame->depth_mm.at<uint16_t>(v, u), expected_mm, 8.0);
  EXPECT_GT(frame->timestamp_ns, 0);
}

TEST(SimRobotTest, ReseedingTheNoiseRepeatsACapturesNoise) {
  Eigen::Vector3d object_W;
  auto robot = MakeRobot(&object_W);
  const Eigen::Vector3d top_W = object_W + Eigen::Vector3d(0, 0, 0.08);
  ASSERT_TRUE(robot->MoveCamera(geometry::LookAt(top_W + Eigen::Vector3d(-0.3, 0.0, 0.4), top_W))
                  .ok());
  robot->ReseedNoise(5);
  auto first = robot->Capture();
  auto second = robot->Capture();  // the noise stream goes on: different noise
  robot->ReseedNoise(5);
  auto again = robot->Capture();
  ASSERT_TRUE(first.ok() && second.ok() && again.ok());
  auto differing = [](const cv::Mat& a, const cv::Mat& b) {
    cv::Mat diff;
    cv::compare(a, b, diff, cv::CMP_NE);
    return cv::countNonZero(diff.reshape(1));
  };
  EXPECT_GT(differing(first->depth_mm, second->depth_mm), 0);
  EXPECT_GT(differing(first->rgb, second->rgb), 0);
  EXPECT_EQ(differing(first->depth_mm, again->depth_mm), 0);
  EXPECT_EQ(differing(first->rgb, again->rgb), 0);
}

TEST(SimRobotTest, MiscalibratedMountIsSeenInImagesAndFixedBySettingTheExtrinsics) {
  auto world = sim::SimWorld::Create().value();
  geometry::RigidTransform X_WO = geometry::RigidTransform::Identity();
  X_WO.translation() = world->workspace_centre_W();
  ASSERT_TRUE(world->AddObject(MakeCylinder(), X_WO).ok());
  ASSERT_TRUE(world->Commit().ok());
  SimRobotOptions options;
  options.camera = geometry::PinholeCamera::Carmine().Scaled(0.25);
  geometry::RigidTransform true_X_EC = options.X_EC;
  true_X_EC.translation() += Eigen::Vector3d(0.02, 0.0, 0.0);  // 2 cm off along E's x
  options.true_X_EC = true_X_EC;
  auto robot = SimRobot::Create(std::move(world), options).value();

  const Eigen::Vector3d top_W = X_WO.translation() + Eigen::Vector3d(0, 0, 0.08);
  const auto X_WC = geometry::LookAt(top_W + Eigen::Vector3d(-0.3, 0.0, 0.4), top_W);
  // The object's pixels as a camera truly at X_WC sees them.
  Eigen::Vector3d unused;
  auto ideal = MakeRobot(&unused);
  ASSERT_TRUE(ideal->MoveCamera(X_WC).ok());
  ASSERT_TRUE(ideal->Capture().ok());
  const cv::Mat truth = ideal->last_ground_truth().instance.clone();
  // How many pixels' object labels differ from that, with the camera sent to X_WC.
  auto differing_pixels = [&]() {
    EXPECT_TRUE(robot->MoveCamera(X_WC).ok());
    auto frame = robot->Capture();
    EXPECT_TRUE(frame.ok()) << frame.status();
    EXPECT_TRUE(frame->X_WC.isApprox(X_WC, 1e-9));  // reported through the extrinsics in use
    return cv::countNonZero(robot->last_ground_truth().instance != truth);
  };
  const int miscalibrated = differing_pixels();
  ASSERT_TRUE(robot->SetHandEyeExtrinsics(true_X_EC).ok());
  EXPECT_TRUE(robot->Status()->X_EC.isApprox(true_X_EC, 1e-12));
  const int calibrated = differing_pixels();
  EXPECT_GT(miscalibrated, 50);  // 2 cm at ~0.5 m: a shift of several pixels along the outline
  EXPECT_LE(calibrated, 2);

  geometry::RigidTransform bad = true_X_EC;
  bad.linear() *= 2.0;
  EXPECT_EQ(robot->SetHandEyeExtrinsics(bad).code(), absl::StatusCode::kInvalidArgument);
}

TEST(SimRobotTest, AntipodalGraspAroundCylinderHolds) {
  Eigen::Vector3d object_W;
  auto robot = MakeRobot(&object_W);
  auto outcome = robot->ExecuteGrasp(TopDownGrasp(object_W + Eigen::Vector3d(0, 0, 0.06)), 0.1, 0.0);
  ASSERT_TRUE(outcome.ok()) << outcome.status();
  EXPECT_TRUE(outcome->held) << outcome->detail;
  EXPECT_EQ(outcome->object_instance_id, 1);
  EXPECT_EQ(outcome->object_name, "test_cylinder");
  EXPECT_NEAR(outcome->width_m, 0.05, 0.003);
  // Midpoint of the contacts: on the axis, at the centre of the pads, which touch the cylinder
  // over their whole 2 cm length: 1 cm above the fingertips at 6 cm, so 7 cm up the axis in O.
  EXPECT_LT((outcome->contact_midpoint_W - (object_W + Eigen::Vector3d(0, 0, 0.07))).norm(), 0.002);
  EXPECT_LT((outcome->contact_midpoint_O - Eigen::Vector3d(0, 0, 0.07)).norm(), 0.002);
  // Pre-shaped to 7 cm the fingers still clear the 5 cm cylinder and hold it; pre-shaped to
  // 4 cm they come down on its top.
  auto pre_shaped = robot->ExecuteGrasp(TopDownGrasp(object_W + Eigen::Vector3d(0, 0, 0.06)), 0.1,
                                        0.07);
  ASSERT_TRUE(pre_shaped.ok()) << pre_shaped.status();
  EXPECT_TRUE(pre_shaped->held) << pre_shaped->detail;
  EXPECT_NEAR(pre_shaped->width_m, 0.05, 0.003);
  auto too_narrow = robot->ExecuteGrasp(TopDownGrasp(object_W + Eigen::Vector3d(0, 0, 0.06)), 0.1,
                                        0.04);
  ASSERT_TRUE(too_narrow.ok()) << too_narrow.status();
  EXPECT_FALSE(too_narrow->held);
  EXPECT_NE(too_narrow->detail.find("collision"), std::string::npos) << too_narrow->detail;
  EXPECT_EQ(robot->ExecuteGrasp(TopDownGrasp(object_W), 0.1, NAN).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(SimRobotTest, GraspsThatCannotHoldAreReported) {
  Eigen::Vector3d object_W;
  auto robot = MakeRobot(&object_W);
  // Beside the object: the fingers close on nothing.
  auto miss = robot->ExecuteGrasp(TopDownGrasp(object_W + Eigen::Vector3d(0.15, 0, 0.03)), 0.1, 0.0);
  ASSERT_TRUE(miss.ok());
  EXPECT_FALSE(miss->held);
  EXPECT_FALSE(miss->contact);
  // Too low: the fingertips would go through the table.
  auto low = robot->ExecuteGrasp(TopDownGrasp(object_W + Eigen::Vector3d(0.15, 0, -0.01)), 0.1, 0.0);
  ASSERT_TRUE(low.ok());
  EXPECT_FALSE(low->held);
  EXPECT_NE(low->detail.find("table"), std::string::npos) << low->detail;
  // Off-centre by 3.2 cm: only the pads' inner edges (2.2 cm from the axis) touch the
  // cylinder's flank, 62 degrees off the closing axis, outside the friction cone.
  auto off = robot->ExecuteGrasp(TopDownGrasp(object_W + Eigen::Vector3d(0.032, 0, 0.05)), 0.1, 0.0);
  ASSERT_TRUE(off.ok());
  EXPECT_TRUE(off->contact);
  EXPECT_FALSE(off->held) << off->detail;
  EXPECT_NE(off->detail.find("not antipodal"), std::string::npos) << off->detail;
  // From the top, straight into the object: the palm collides during the approach.
  geometry::RigidTransform deep = TopDownGrasp(object_W + Eigen::Vector3d(0, 0, 0.01));
  auto collide = robot->ExecuteGrasp(deep, 0.1, 0.0);
  ASSERT_TRUE(collide.ok());
  EXPECT_FALSE(collide->held);
  EXPECT_NE(collide->detail.find("collision"), std::string::npos) << collide->detail;
}

// The finger is a pad (20 mm wide): off-centre by 2.1 cm, the pad's inner edge still touches the
// cylinder 1.1 cm from its axis (26 degrees, inside the 34-degree cone) and holds, where a
// single ray at the fingertip centre meets the flank at 57 degrees and slips.
TEST(SimRobotTest, FingerPadHoldsWhereASingleFingertipRaySlips) {
  Eigen::Vector3d object_W;
  auto pad_robot = MakeRobot(&object_W);
  const geometry::RigidTransform X_WG = TopDownGrasp(object_W + Eigen::Vector3d(0.021, 0, 0.05));
  auto pad = pad_robot->ExecuteGrasp(X_WG, 0.1, 0.0);
  ASSERT_TRUE(pad.ok()) << pad.status();
  EXPECT_TRUE(pad->held) << pad->detail;
  // The contact patches' centres are the pads' edges at x = 1.1 cm.
  EXPECT_NEAR(pad->contact_midpoint_W.x() - object_W.x(), 0.011, 0.002);
  EXPECT_NEAR(pad->width_m, 2 * std::sqrt(0.025 * 0.025 - 0.011 * 0.011), 0.003);

  SimRobotOptions options;
  options.finger_pad_width_m = 0;
  options.finger_pad_length_m = 0;
  auto tip_robot = CreateRobot(&object_W, options).value();
  auto tip = tip_robot->ExecuteGrasp(X_WG, 0.1, 0.0);
  ASSERT_TRUE(tip.ok()) << tip.status();
  EXPECT_TRUE(tip->contact);
  EXPECT_FALSE(tip->held);
  EXPECT_NE(tip->detail.find("not antipodal"), std::string::npos) << tip->detail;
  // The single ray is the fingertip's.
  EXPECT_NE(tip->detail.find("patches of 1 and 1 rays, 0 and 0 mm from the fingertips"),
            std::string::npos)
      << tip->detail;

  options.finger_pad_length_m = 0.2;  // longer than the finger
  auto bad = CreateRobot(&object_W, options);
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(bad.status().message().find("finger pad"), std::string::npos) << bad.status();
}

TEST(SimRobotTest, EStopLatchesUntilReset) {
  Eigen::Vector3d object_W;
  auto robot = MakeRobot(&object_W);
  robot->EStop();
  EXPECT_TRUE(robot->Status()->estopped);
  EXPECT_EQ(robot->Capture().status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(robot->MoveCamera(geometry::LookAt({0.3, 0, 0.5}, object_W)).code(),
            absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(robot->SetGripper(true).code(), absl::StatusCode::kFailedPrecondition);
  ASSERT_TRUE(robot->Reset().ok());
  EXPECT_FALSE(robot->Status()->estopped);
  EXPECT_TRUE(robot->Capture().ok());
}

TEST(SimRobotTest, RejectsUnreachablePoses) {
  Eigen::Vector3d object_W;
  auto robot = MakeRobot(&object_W);
  geometry::RigidTransform far = geometry::RigidTransform::Identity();
  far.translation() = Eigen::Vector3d(3, 0, 0.5);
  const absl::Status status = robot->MoveEndEffector(far);
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(status.message().find("reach"), std::string::npos);
}

TEST(ScanTest, ScansKeyframesIntoASceneLog) {
  Eigen::Vector3d object_W;
  auto robot = MakeRobot(&object_W);
  std::mt19937 rng(2);
  robot::ScanTrajectoryOptions options;
  options.duration_s = 6;
  options.target_W = object_W;
  const auto trajectory = robot::MakeScanTrajectory(options, &rng);
  const auto dir = std::filesystem::temp_directory_path() / "don_scan_test";
  std::filesystem::remove_all(dir);
  auto log = scene::SceneLog::Create(dir, robot->camera());
  ASSERT_TRUE(log.ok());
  int callbacks = 0;
  auto summary = ScanScene(*robot, trajectory, {}, &*log,
                           [&](int, const RgbdFrame&, int, int) {
                             ++callbacks;
                             return absl::OkStatus();
                           });
  ASSERT_TRUE(summary.ok()) << summary.status();
  EXPECT_EQ(summary->trajectory_poses, 180);
  EXPECT_GT(summary->kept_frames, 5);
  EXPECT_LT(summary->kept_frames, 180);
  EXPECT_EQ(callbacks, summary->kept_frames);
  auto read = scene::SceneLog::Open(dir);
  ASSERT_TRUE(read.ok());
  EXPECT_EQ(static_cast<int>(read->frames().size()), summary->kept_frames);
  for (int index : read->FrameIndices()) {
    EXPECT_TRUE(read->X_WC(index)->isApprox(trajectory[index].X_WC, 1e-9));
  }
  // A second scan into the same (non-empty) log is refused.
  EXPECT_EQ(ScanScene(*robot, trajectory, {}, &*log, nullptr).status().code(),
            absl::StatusCode::kFailedPrecondition);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace don::robot
