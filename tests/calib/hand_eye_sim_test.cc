// Hand-eye calibration against the simulator's ground truth: a rendered chessboard target on the
// table, a wrist camera whose true X_EC is perturbed from the nominal one, noisy reported
// end-effector poses and noisy corners.
//
// Noise model (per view):
//   reported X_WE = true X_WE * (Exp(w), dt) with w ~ N(0, (0.1 deg / sqrt 3)^2 I) and
//   dt ~ N(0, (1 mm / sqrt 3)^2 I): 1 mm RMS position error of the flange and 0.1 deg RMS
//   orientation error (1 mm over a 0.6 m arm), standing in for joint-level encoder noise;
//   detected corners + N(0, 0.3^2) px per coordinate (on top of the detector's own error).
//
// DON_HANDEYE_SETUPS=20 ./calib_test --gtest_filter='HandEyeSimTest.RandomSetups' runs 20
// setups (default 3), prints a table and a final
//   RESULT handeye_max_rot_deg=... handeye_max_trans_mm=...
// line.

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <random>

#include "core/calib/chessboard.h"
#include "core/calib/hand_eye.h"
#include "core/sim_robot/sim_robot.h"
#include "core/sim/chessboard_target.h"
#include "core/sim/world.h"
#include "gtest/gtest.h"

namespace don::calib {
namespace {

using geometry::RigidTransform;

constexpr double kDeg = M_PI / 180.0;

RigidTransform SmallPose(const Eigen::Vector3d& w, const Eigen::Vector3d& t) {
  RigidTransform X = RigidTransform::Identity();
  if (w.norm() > 0) X.linear() = Eigen::AngleAxisd(w.norm(), w.normalized()).toRotationMatrix();
  X.translation() = t;
  return X;
}

Eigen::Vector3d RandomUnit(std::mt19937* rng) {
  std::normal_distribution<double> normal(0, 1);
  Eigen::Vector3d v(normal(*rng), normal(*rng), normal(*rng));
  return v.normalized();
}

struct SimSetup {
  std::unique_ptr<robot::SimRobot> robot;
  RigidTransform X_EC_nominal, X_EC_true, X_WB_true;
  Eigen::Vector3d board_centre_W;
};

SimSetup MakeSetup(uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> unit(-1, 1);
  SimSetup setup;
  auto world = sim::SimWorld::Create().value();
  const sim::ChessboardTargetOptions target;
  RigidTransform X_WO = SmallPose(
      Eigen::Vector3d(0, 0, 15 * kDeg * unit(rng)),
      world->workspace_centre_W() + Eigen::Vector3d(0.03 * unit(rng), 0.03 * unit(rng), 0));
  EXPECT_TRUE(world->AddObject(sim::MakeChessboardTarget(target), X_WO).ok());
  EXPECT_TRUE(world->Commit().ok());
  setup.X_WB_true = X_WO * sim::ChessboardTargetX_OB(target);
  setup.board_centre_W = X_WO * Eigen::Vector3d(0, 0, target.thickness_m);
  // True extrinsics: nominal perturbed by 1-2 deg and 5-10 mm in random directions.
  setup.X_EC_nominal = robot::SimRobotOptions::DefaultX_EC();
  const double angle = (1.5 + 0.5 * unit(rng)) * kDeg;
  const double offset = 0.0075 + 0.0025 * unit(rng);
  setup.X_EC_true =
      setup.X_EC_nominal * SmallPose(angle * RandomUnit(&rng), offset * RandomUnit(&rng));
  robot::SimRobotOptions options;
  options.X_EC = setup.X_EC_true;
  options.seed = seed;
  setup.robot = robot::SimRobot::Create(std::move(world), options).value();
  return setup;
}

// Camera poses around the board: 0.45-0.6 m away, tilted 20-50 deg from vertical, azimuths
// spread round the board, rolled up to 60 deg (large rotations make X_EC observable).
std::vector<RigidTransform> CameraPoses(const SimSetup& setup, int count, std::mt19937* rng) {
  std::uniform_real_distribution<double> unit(-1, 1);
  std::vector<RigidTransform> poses;
  for (int k = 0; k < count; ++k) {
    const double distance = 0.525 + 0.075 * unit(*rng);
    const double tilt = (35 + 15 * unit(*rng)) * kDeg;
    const double azimuth = 2 * M_PI * (k + 0.3 * unit(*rng)) / count;
    const Eigen::Vector3d target =
        setup.board_centre_W + Eigen::Vector3d(0.02 * unit(*rng), 0.02 * unit(*rng), 0);
    const Eigen::Vector3d eye =
        target + distance * Eigen::Vector3d(std::sin(tilt) * std::cos(azimuth),
                                            std::sin(tilt) * std::sin(azimuth), std::cos(tilt));
    poses.push_back(
        geometry::LookAt(eye, target, Eigen::Vector3d::UnitY(), 60 * kDeg * unit(*rng)));
  }
  return poses;
}

struct SetupOutcome {
  HandEyeResult result;
  double rotation_error_deg = 0, translation_error_mm = 0;
  double nominal_rotation_error_deg = 0, nominal_translation_error_mm = 0;
  double closed_form_rotation_error_deg = 0, closed_form_translation_error_mm = 0;
  int views_detected = 0, views_planned = 0;
  double detection_rms_px = 0;  // detector vs ground-truth projection, before added noise
};

absl::StatusOr<SetupOutcome> RunSetup(uint32_t seed, int num_poses) {
  SimSetup setup = MakeSetup(seed);
  std::mt19937 rng(seed * 7919u + 1);
  std::normal_distribution<double> corner_noise(0, 0.3);
  std::normal_distribution<double> rotation_noise(0, 0.1 * kDeg / std::sqrt(3.0));
  std::normal_distribution<double> translation_noise(0, 0.001 / std::sqrt(3.0));
  const ChessboardGeometry board;  // 9 x 6, 3 cm: the target's defaults
  const std::vector<Eigen::Vector3d> p_B = board.CornerPoints_B();
  SetupOutcome outcome;
  outcome.views_planned = num_poses;
  std::vector<HandEyeView> views;
  double detection_sum = 0;
  for (const RigidTransform& X_WC_planned : CameraPoses(setup, num_poses, &rng)) {
    // The robot plans with the nominal extrinsics; the camera really sits at X_WE * X_EC_true.
    const RigidTransform X_WE = X_WC_planned * setup.X_EC_nominal.inverse();
    if (absl::Status status = setup.robot->MoveEndEffector(X_WE); !status.ok()) return status;
    absl::StatusOr<robot::RgbdFrame> frame = setup.robot->Capture();
    if (!frame.ok()) return frame.status();
    absl::StatusOr<ChessboardDetection> detection = DetectChessboard(frame->rgb, board);
    if (!detection.ok()) continue;
    HandEyeView view;
    view.name = "view" + std::to_string(views.size());
    const RigidTransform X_CB = frame->X_WC.inverse() * setup.X_WB_true;
    for (size_t k = 0; k < p_B.size(); ++k) {
      const Eigen::Vector2d truth = setup.robot->camera().Project(X_CB * p_B[k]);
      detection_sum += (detection->corners_px[k] - truth).squaredNorm();
      view.corners_px.push_back(detection->corners_px[k] +
                                Eigen::Vector2d(corner_noise(rng), corner_noise(rng)));
    }
    const Eigen::Vector3d w(rotation_noise(rng), rotation_noise(rng), rotation_noise(rng));
    const Eigen::Vector3d t(translation_noise(rng), translation_noise(rng), translation_noise(rng));
    view.X_WE = X_WE * SmallPose(w, t);
    views.push_back(std::move(view));
  }
  outcome.views_detected = static_cast<int>(views.size());
  if (!views.empty())
    outcome.detection_rms_px = std::sqrt(detection_sum / (views.size() * p_B.size()));
  HandEyeOptions options;  // the noise model of the simulation
  options.corner_sigma_px = 0.3;
  options.pose_sigma_translation_m = 0.001 / std::sqrt(3.0);
  options.pose_sigma_rotation_deg = 0.1 / std::sqrt(3.0);
  absl::StatusOr<HandEyeResult> result = SolveHandEye(setup.robot->camera(), views, options);
  if (!result.ok()) return result.status();
  outcome.result = *std::move(result);
  outcome.rotation_error_deg =
      geometry::RotationAngleBetween(outcome.result.X_EC, setup.X_EC_true) / kDeg;
  outcome.translation_error_mm =
      geometry::TranslationBetween(outcome.result.X_EC, setup.X_EC_true) * 1000;
  outcome.closed_form_rotation_error_deg =
      geometry::RotationAngleBetween(outcome.result.X_EC_closed_form, setup.X_EC_true) / kDeg;
  outcome.closed_form_translation_error_mm =
      geometry::TranslationBetween(outcome.result.X_EC_closed_form, setup.X_EC_true) * 1000;
  outcome.nominal_rotation_error_deg =
      geometry::RotationAngleBetween(setup.X_EC_nominal, setup.X_EC_true) / kDeg;
  outcome.nominal_translation_error_mm =
      geometry::TranslationBetween(setup.X_EC_nominal, setup.X_EC_true) * 1000;
  return outcome;
}

TEST(HandEyeSimTest, RenderedBoardIsDetectedInCanonicalOrder) {
  SimSetup setup = MakeSetup(11);
  std::mt19937 rng(5);
  const ChessboardGeometry board;
  const std::vector<Eigen::Vector3d> p_B = board.CornerPoints_B();
  int detected = 0;
  // Include views rolled by 180 degrees: the detector's order must follow the board, not the image.
  std::vector<RigidTransform> poses = CameraPoses(setup, 6, &rng);
  for (int k = 0; k < 2; ++k) {
    poses.push_back(poses[k] * SmallPose(Eigen::Vector3d(0, 0, M_PI), Eigen::Vector3d::Zero()));
  }
  for (const RigidTransform& X_WC_planned : poses) {
    ASSERT_TRUE(setup.robot->MoveCamera(X_WC_planned).ok());
    absl::StatusOr<robot::RgbdFrame> frame = setup.robot->Capture();
    ASSERT_TRUE(frame.ok()) << frame.status();
    absl::StatusOr<ChessboardDetection> detection = DetectChessboard(frame->rgb, board);
    if (!detection.ok()) continue;
    ++detected;
    const RigidTransform X_CB = frame->X_WC.inverse() * setup.X_WB_true;
    double sum = 0, worst = 0;
    for (size_t k = 0; k < p_B.size(); ++k) {
      const double e =
          (detection->corners_px[k] - setup.robot->camera().Project(X_CB * p_B[k])).norm();
      sum += e * e;
      worst = std::max(worst, e);
    }
    EXPECT_LT(std::sqrt(sum / p_B.size()), 0.25);
    EXPECT_LT(worst, 0.6);
  }
  EXPECT_GE(detected, 7);
}

TEST(HandEyeSimTest, RandomSetups) {
  int setups = 3;
  if (const char* env = std::getenv("DON_HANDEYE_SETUPS")) setups = std::max(1, std::atoi(env));
  const int poses = 15;
  double max_rotation_deg = 0, max_translation_mm = 0;
  std::printf("%5s %5s %9s %9s %8s %8s %9s %9s %8s %8s %6s\n", "setup", "views", "nominal_deg",
              "nominal_mm", "cf_deg", "cf_mm", "err_deg", "err_mm", "std_deg", "std_mm", "rms_px");
  for (int s = 0; s < setups; ++s) {
    const uint32_t seed = 1000 + s;
    absl::StatusOr<SetupOutcome> outcome = RunSetup(seed, poses);
    ASSERT_TRUE(outcome.ok()) << "setup " << s << ": " << outcome.status();
    const HandEyeResult& r = outcome->result;
    std::printf("%5d %2d/%2d %11.3f %10.2f %8.3f %8.2f %9.4f %9.3f %8.4f %8.3f %6.3f\n", s,
                outcome->views_detected, outcome->views_planned,
                outcome->nominal_rotation_error_deg, outcome->nominal_translation_error_mm,
                outcome->closed_form_rotation_error_deg, outcome->closed_form_translation_error_mm,
                outcome->rotation_error_deg, outcome->translation_error_mm,
                r.rotation_std_total_deg, r.translation_std_total_mm, r.rms_px);
    EXPECT_GE(outcome->views_detected, 12) << "setup " << s;
    EXPECT_LT(outcome->detection_rms_px, 0.25) << "setup " << s;
    EXPECT_LT(outcome->rotation_error_deg, 0.2) << "setup " << s;
    EXPECT_LT(outcome->translation_error_mm, 2.0) << "setup " << s;
    max_rotation_deg = std::max(max_rotation_deg, outcome->rotation_error_deg);
    max_translation_mm = std::max(max_translation_mm, outcome->translation_error_mm);
  }
  std::printf("RESULT handeye_max_rot_deg=%.4f handeye_max_trans_mm=%.3f setups=%d\n",
              max_rotation_deg, max_translation_mm, setups);
}

}  // namespace
}  // namespace don::calib
