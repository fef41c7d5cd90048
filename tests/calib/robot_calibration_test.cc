// Robot-driven hand-eye calibration against the simulator: a chessboard target on the table, a
// wrist camera mounted off its nominal extrinsics (SimRobotOptions::true_X_EC), views planned
// around the board's guessed place, and the error paths (no board, too few views, degenerate
// motion, e-stop).

#include "core/calib/robot_calibration.h"

#include <cmath>
#include <cstdio>
#include <memory>

#include "core/sim_robot/sim_robot.h"
#include "core/sim/chessboard_target.h"
#include "core/sim/world.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace don::calib {
namespace {

using geometry::RigidTransform;
using ::testing::HasSubstr;

constexpr double kDeg = M_PI / 180.0;

struct Bench {
  std::unique_ptr<robot::SimRobot> robot;
  std::unique_ptr<sim::ScopedChessboardTarget> target;
  RigidTransform X_EC_nominal, X_EC_true;
};

// A robot whose camera sits 8 mm and 1.5 degrees off the nominal mount, with the board near the
// workspace centre (2 cm off and turned 10 degrees from where the guess will say).
Bench MakeBench(double camera_scale, uint32_t seed,
                const sim::ChessboardTargetOptions& target = {}) {
  Bench bench;
  auto world = sim::SimWorld::Create().value();
  sim::SimWorld* world_ptr = world.get();
  EXPECT_TRUE(world->Commit().ok());
  robot::SimRobotOptions options;
  options.camera = options.camera.Scaled(camera_scale);
  options.seed = seed;
  bench.X_EC_nominal = options.X_EC;
  bench.X_EC_true = PerturbedMount(options.X_EC, 0.008, 1.5 * kDeg, seed);
  options.true_X_EC = bench.X_EC_true;
  bench.robot = robot::SimRobot::Create(std::move(world), options).value();
  RigidTransform X_WO = RigidTransform::Identity();
  X_WO.linear() = Eigen::AngleAxisd(10 * kDeg, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  X_WO.translation() = world_ptr->workspace_centre_W() + Eigen::Vector3d(0.02, -0.01, 0);
  bench.target = sim::ScopedChessboardTarget::Place(world_ptr, X_WO, target).value();
  return bench;
}

RobotCalibrationOptions GuessedOptions(const Bench& bench) {
  RobotCalibrationOptions options;
  options.X_WB_guess = BoardLyingFlat_WB(options.board, bench.robot->world().workspace_centre_W());
  options.solver.pose_sigma_translation_m = 0;  // the simulated arm reports exact poses
  options.solver.pose_sigma_rotation_deg = 0;
  return options;
}

double RotationErrorDeg(const RigidTransform& a, const RigidTransform& b) {
  return geometry::RotationAngleBetween(a, b) / kDeg;
}
double TranslationErrorMm(const RigidTransform& a, const RigidTransform& b) {
  return geometry::TranslationBetween(a, b) * 1000;
}

TEST(RobotCalibrationTest, PlannedViewsSeeTheWholeBoardFromTiltedRolledViewpoints) {
  const geometry::PinholeCamera camera = geometry::PinholeCamera::Carmine();
  const ChessboardGeometry board;
  const RigidTransform X_WB = BoardLyingFlat_WB(board, Eigen::Vector3d(0.6, 0.1, 0), 20 * kDeg);
  EXPECT_LT((BoardCentre_W(board, X_WB) - Eigen::Vector3d(0.6, 0.1, 0)).norm(), 1e-12);
  EXPECT_NEAR(X_WB.linear().col(2).z(), -1.0, 1e-12);  // z_B into the table
  CalibrationViewOptions options;
  const std::vector<RigidTransform> views =
      PlanCalibrationViews(camera, board, X_WB, options).value();
  ASSERT_EQ(views.size(), 16u);
  const std::vector<Eigen::Vector3d> p_B = board.CornerPoints_B();
  double min_tilt = 180, max_tilt = 0, min_roll = 180, max_roll = -180;
  for (const RigidTransform& X_WC : views) {
    // The optical axis against the board normal (up): 30..50 degrees.
    const double tilt = std::acos(-X_WC.linear().col(2).z()) / kDeg;
    min_tilt = std::min(min_tilt, tilt);
    max_tilt = std::max(max_tilt, tilt);
    const RigidTransform X_CB = X_WC.inverse() * X_WB;
    for (const Eigen::Vector3d& p : p_B) {
      const Eigen::Vector3d p_C = X_CB * p;
      ASSERT_GT(p_C.z(), 0.2);
      const Eigen::Vector2d uv = camera.Project(p_C);
      // Inside the image with a margin for a few centimetres of error in the guess.
      EXPECT_TRUE(uv.x() > 40 && uv.x() < camera.width() - 40 && uv.y() > 30 &&
                  uv.y() < camera.height() - 30)
          << uv.transpose();
    }
  }
  EXPECT_GE(min_tilt, 30 - 0.5);  // the aim jitter moves the axis a little
  EXPECT_LE(max_tilt, 50 + 0.5);
  EXPECT_GT(max_tilt - min_tilt, 15);
  // Relative rotations between views (in W): large ones about the vertical (going round the
  // board) and large ones about axes far from it (tilt and roll): two non-parallel axes.
  double largest_about_vertical_deg = 0, largest_about_other_deg = 0;
  for (size_t i = 0; i < views.size(); ++i) {
    for (size_t j = i + 1; j < views.size(); ++j) {
      const Eigen::AngleAxisd relative(views[j].linear() * views[i].linear().transpose());
      const double angle_deg = relative.angle() / kDeg;
      const double axis_from_vertical_deg = std::acos(std::abs(relative.axis().z())) / kDeg;
      if (axis_from_vertical_deg < 30) {
        largest_about_vertical_deg = std::max(largest_about_vertical_deg, angle_deg);
      } else if (axis_from_vertical_deg > 45) {
        largest_about_other_deg = std::max(largest_about_other_deg, angle_deg);
      }
    }
  }
  EXPECT_GT(largest_about_vertical_deg, 60);
  EXPECT_GT(largest_about_other_deg, 30);

  options.num_views = 2;
  EXPECT_EQ(PlanCalibrationViews(camera, board, X_WB, options).status().code(),
            absl::StatusCode::kInvalidArgument);
  options.num_views = 16;
  options.tilt_min_deg = 60;  // above tilt_max
  EXPECT_THAT(std::string(PlanCalibrationViews(camera, board, X_WB, options).status().message()),
              HasSubstr("tilt range"));
}

TEST(RobotCalibrationTest, PerturbedMountIsOffByExactlyTheGivenAmounts) {
  const RigidTransform X_EC = robot::SimRobotOptions::DefaultX_EC();
  const RigidTransform moved = PerturbedMount(X_EC, 0.008, 1.5 * kDeg, 7);
  EXPECT_NEAR(TranslationErrorMm(moved, X_EC), 8.0, 1e-9);
  EXPECT_NEAR(RotationErrorDeg(moved, X_EC), 1.5, 1e-9);
  EXPECT_TRUE(PerturbedMount(X_EC, 0.008, 1.5 * kDeg, 7).isApprox(moved));
  EXPECT_FALSE(PerturbedMount(X_EC, 0.008, 1.5 * kDeg, 8).isApprox(moved));
}

TEST(RobotCalibrationTest, RecoversAMiscalibratedMount) {
  // Full resolution: the accuracy; quarter resolution (the server tests' camera): looser.
  struct Case {
    double scale, max_rotation_deg, max_translation_mm;
  };
  for (const Case& c : {Case{1.0, 0.2, 2.0}, Case{0.25, 0.5, 3.0}}) {
    SCOPED_TRACE(c.scale);
    Bench bench = MakeBench(c.scale, 3);
    const RigidTransform X_WE_start = bench.robot->Status()->X_WE;
    int calls = 0;
    absl::StatusOr<RobotCalibrationResult> result =
        CalibrateHandEyeWithRobot(*bench.robot, GuessedOptions(bench), [&](int done, int total) {
          EXPECT_EQ(done, ++calls);
          EXPECT_EQ(total, 16);
          return absl::OkStatus();
        });
    ASSERT_TRUE(result.ok()) << result.status();
    EXPECT_EQ(calls, 16);
    EXPECT_EQ(result->views_planned, 16);
    EXPECT_GE(result->views_board_found, 14);
    EXPECT_EQ(result->views_unreachable, 0);
    EXPECT_EQ(result->views_board_found + static_cast<int>(result->skipped.size()), 16);
    EXPECT_TRUE(result->X_EC_before.isApprox(bench.X_EC_nominal));
    const HandEyeResult& r = result->hand_eye;
    std::printf(
        "scale %.2f: %d/%d views, error %.4f deg %.3f mm (nominal %.2f deg %.1f mm), "
        "std %.4f deg %.3f mm, rms %.3f px\n",
        c.scale, result->views_board_found, result->views_planned,
        RotationErrorDeg(r.X_EC, bench.X_EC_true), TranslationErrorMm(r.X_EC, bench.X_EC_true),
        RotationErrorDeg(bench.X_EC_nominal, bench.X_EC_true),
        TranslationErrorMm(bench.X_EC_nominal, bench.X_EC_true), r.rotation_std_total_deg,
        r.translation_std_total_mm, r.rms_px);
    EXPECT_LT(RotationErrorDeg(r.X_EC, bench.X_EC_true), c.max_rotation_deg);
    EXPECT_LT(TranslationErrorMm(r.X_EC, bench.X_EC_true), c.max_translation_mm);
    EXPECT_LT(r.rms_px, 0.5);
    EXPECT_GT(r.rotation_std_total_deg, 0);
    EXPECT_GT(r.translation_std_total_mm, 0);
    EXPECT_LT(TranslationErrorMm(r.X_WB, bench.target->X_WB()), 3 * c.max_translation_mm);
    // Back where it started; the extrinsics in use are untouched.
    EXPECT_TRUE(bench.robot->Status()->X_WE.isApprox(X_WE_start, 1e-9));
    EXPECT_TRUE(bench.robot->Status()->X_EC.isApprox(bench.X_EC_nominal));
  }
}

TEST(RobotCalibrationTest, NoBoardInViewIsAClearError) {
  Bench bench = MakeBench(0.25, 3);
  RobotCalibrationOptions options = GuessedOptions(bench);
  // The guess is 0.6 m off: every view looks at bare table.
  options.X_WB_guess.translation() += Eigen::Vector3d(0, 0.6, 0);
  absl::StatusOr<RobotCalibrationResult> result = CalibrateHandEyeWithRobot(*bench.robot, options);
  EXPECT_EQ(result.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(std::string(result.status().message()),
              HasSubstr("9 x 6 chessboard (30.0 mm squares) was found in none of the 16 views"));

  // Removing the target puts the (empty) world back: no board anywhere.
  ASSERT_TRUE(bench.target->Remove().ok());
  EXPECT_TRUE(bench.robot->world().objects().empty());
  result = CalibrateHandEyeWithRobot(*bench.robot, GuessedOptions(bench));
  EXPECT_EQ(result.status().code(), absl::StatusCode::kFailedPrecondition);
}

TEST(RobotCalibrationTest, TooFewViewsWithTheBoardIsAClearError) {
  Bench bench = MakeBench(0.5, 3);
  RobotCalibrationOptions options = GuessedOptions(bench);
  std::vector<RigidTransform> views =
      PlanCalibrationViews(bench.robot->camera(), options.board, options.X_WB_guess).value();
  // Four good views, then four looking at the bare table 0.6 m away.
  views.resize(8);
  for (int k = 4; k < 8; ++k) views[k].translation() += Eigen::Vector3d(0, 0.6, 0);
  options.X_WC_views = views;
  absl::StatusOr<RobotCalibrationResult> result = CalibrateHandEyeWithRobot(*bench.robot, options);
  EXPECT_EQ(result.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(std::string(result.status().message()),
              HasSubstr("found in only 4 of 8 views (calibration needs 6)"));
  EXPECT_THAT(std::string(result.status().message()), HasSubstr("view 5: board not found"));
}

TEST(RobotCalibrationTest, PureTranslationIsDegenerate) {
  Bench bench = MakeBench(0.5, 3);
  RobotCalibrationOptions options = GuessedOptions(bench);
  const RigidTransform first =
      PlanCalibrationViews(bench.robot->camera(), options.board, options.X_WB_guess)->front();
  for (int k = 0; k < 8; ++k) {
    RigidTransform X_WC = first;
    X_WC.translation() += Eigen::Vector3d(0.01 * (k % 3), 0.01 * (k / 3), 0.005 * k);
    options.X_WC_views.push_back(X_WC);
  }
  absl::StatusOr<RobotCalibrationResult> result = CalibrateHandEyeWithRobot(*bench.robot, options);
  EXPECT_EQ(result.status().code(), absl::StatusCode::kInvalidArgument) << result.status();
  EXPECT_THAT(std::string(result.status().message()), HasSubstr("pure translation"));
}

TEST(RobotCalibrationTest, EStoppedRobotFailsBeforeMoving) {
  Bench bench = MakeBench(0.25, 3);
  bench.robot->EStop();
  absl::StatusOr<RobotCalibrationResult> result =
      CalibrateHandEyeWithRobot(*bench.robot, GuessedOptions(bench));
  EXPECT_EQ(result.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(std::string(result.status().message()), HasSubstr("e-stopped"));
}

TEST(RobotCalibrationTest, ProgressCanStopTheCalibration) {
  Bench bench = MakeBench(0.25, 3);
  absl::StatusOr<RobotCalibrationResult> result = CalibrateHandEyeWithRobot(
      *bench.robot, GuessedOptions(bench),
      [](int done, int) { return done == 3 ? absl::CancelledError("stop") : absl::OkStatus(); });
  EXPECT_EQ(result.status().code(), absl::StatusCode::kCancelled);
}

TEST(ScopedChessboardTargetTest, SetsTheObjectsAsideAndPutsThemBack) {
  auto world = sim::SimWorld::Create().value();
  const sim::ChessboardTargetOptions small;
  RigidTransform X_WO = RigidTransform::Identity();
  X_WO.translation() = Eigen::Vector3d(0.5, 0.1, 0);
  ASSERT_TRUE(world->AddObject(sim::MakeChessboardTarget(small), X_WO).ok());
  X_WO.translation() = Eigen::Vector3d(0.7, -0.1, 0);
  ASSERT_TRUE(world->AddObject(sim::MakeChessboardTarget(small), X_WO).ok());
  ASSERT_TRUE(world->Commit().ok());
  {
    RigidTransform X_WT = RigidTransform::Identity();
    X_WT.translation() = Eigen::Vector3d(0.6, 0, 0);
    auto target = sim::ScopedChessboardTarget::Place(world.get(), X_WT).value();
    ASSERT_EQ(world->objects().size(), 1u);
    EXPECT_EQ(world->objects()[0].model->name, "chessboard_target");
    EXPECT_TRUE(target->X_WB().isApprox(X_WT * sim::ChessboardTargetX_OB()));
    // Renderable while it lies there.
    EXPECT_TRUE(
        world
            ->Render(geometry::PinholeCamera::Carmine().Scaled(0.25),
                     geometry::LookAt(Eigen::Vector3d(0.6, 0, 0.5), Eigen::Vector3d(0.6, 0, 0)))
            .ok());
  }  // the destructor puts the objects back
  ASSERT_EQ(world->objects().size(), 2u);
  EXPECT_EQ(world->objects()[1].instance_id, 2);
  EXPECT_TRUE(world->objects()[1].X_WO.isApprox(X_WO));
  EXPECT_TRUE(
      world
          ->Render(geometry::PinholeCamera::Carmine().Scaled(0.25),
                   geometry::LookAt(Eigen::Vector3d(0.6, 0, 0.5), Eigen::Vector3d(0.6, 0, 0)))
          .ok());
}

}  // namespace
}  // namespace don::calib
