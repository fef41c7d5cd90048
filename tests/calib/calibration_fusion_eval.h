#pragma once
// Does hand-eye calibration pay off in the reconstruction? One simulated robot whose wrist camera
// sits off its nominal mount scans the same arrangement twice: once reporting poses through the
// nominal X_EC, once after a robot-driven calibration (calib::CalibrateHandEyeWithRobot) has
// been applied. Both scenes are processed (fusion::ProcessScene: TSDF fusion, change detection,
// rendered depth) and their rendered depth is compared with the simulator's noiseless depth on
// the true object pixels (fusion::testing::EvaluateScene). Same seed for both scans: the same
// objects, poses, deformations, light and trajectory; only the extrinsics in use differ.
//
// Shared by tests/calib/calibration_fusion_test.cc (small scene) and
// bench/calibration_fusion_bench.cc (the report). Reads simulator ground truth: evaluation only.

#include <filesystem>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/strings/str_cat.h"
#include "core/calib/robot_calibration.h"
#include "core/common/status_macros.h"
#include "core/fusion/scene_processor.h"
#include "core/sim_robot/collect.h"
#include "core/sim_robot/sim_robot.h"
#include "core/scene/scene_log.h"
#include "core/sim/chessboard_target.h"
#include "core/sim/object_library.h"
#include "core/sim/world.h"
#include "tests/fusion/fusion_eval.h"

namespace don::calib::testing {

struct FusionComparisonOptions {
  double camera_scale = 1.0;  ///< of the 640 x 480 camera
  double mount_error_mm = 8.0;
  double mount_error_deg = 1.5;
  uint32_t mount_seed = 1;
  std::vector<std::string> objects = {"mug"};
  double scan_duration_s = 20.0;
  double voxel_size_mm = 3.0;
  int views = 16;       ///< calibration views
  uint32_t seed = 1;    ///< arrangement, light, trajectory, sensor noise
  int eval_stride = 1;  ///< evaluate every stride-th frame
};

struct FusionComparison {
  RobotCalibrationResult calibration;
  geometry::RigidTransform X_EC_nominal, X_EC_true;
  double nominal_rotation_error_deg = 0, nominal_translation_error_mm = 0;
  double calibrated_rotation_error_deg = 0, calibrated_translation_error_mm = 0;
  fusion::testing::SceneEvaluation nominal, calibrated;
  int nominal_frames = 0, calibrated_frames = 0;
};

/// Writes the two scenes to out_dir/nominal and out_dir/calibrated (which must not exist yet).
inline absl::StatusOr<FusionComparison> CompareFusionWithCalibration(
    const std::filesystem::path& out_dir, const FusionComparisonOptions& options) {
  constexpr double kDeg = M_PI / 180.0;
  DON_ASSIGN_OR_RETURN(sim::ObjectLibrary library, sim::ObjectLibrary::Create());
  std::vector<std::shared_ptr<const sim::ObjectModel>> models;
  for (const std::string& name : options.objects) {
    DON_ASSIGN_OR_RETURN(auto model, library.Load(name));
    models.push_back(model);
  }
  DON_ASSIGN_OR_RETURN(std::unique_ptr<sim::SimWorld> world, sim::SimWorld::Create());
  DON_RETURN_IF_ERROR(world->Commit());
  robot::SimRobotOptions robot_options;
  robot_options.camera = robot_options.camera.Scaled(options.camera_scale);
  robot_options.seed = options.seed;
  FusionComparison comparison;
  comparison.X_EC_nominal = robot_options.X_EC;
  comparison.X_EC_true = PerturbedMount(robot_options.X_EC, options.mount_error_mm * 1e-3,
                                        options.mount_error_deg * kDeg, options.mount_seed);
  robot_options.true_X_EC = comparison.X_EC_true;
  DON_ASSIGN_OR_RETURN(std::unique_ptr<robot::SimRobot> robot,
                       robot::SimRobot::Create(std::move(world), robot_options));

  robot::CollectSceneOptions collect_options;
  collect_options.duration_s = options.scan_duration_s;
  fusion::ProcessOptions process_options;
  process_options.fusion.voxel_size_m = options.voxel_size_mm * 1e-3;
  process_options.write_overview = false;
  auto scan_and_evaluate = [&](const std::string& name, fusion::testing::SceneEvaluation* result,
                               int* frames) -> absl::Status {
    const std::filesystem::path dir = out_dir / name;
    if (std::filesystem::exists(dir)) {
      return absl::AlreadyExistsError(absl::StrCat(dir.string(), " exists already"));
    }
    std::mt19937 rng(options.seed);  // the same arrangement and trajectory for both scans
    DON_ASSIGN_OR_RETURN(scene::SceneLog log, scene::SceneLog::Create(dir, robot->camera()));
    DON_ASSIGN_OR_RETURN(const robot::CollectedScene collected,
                         robot::CollectScene(*robot, models, collect_options, &rng, &log));
    *frames = collected.scan.kept_frames;
    DON_RETURN_IF_ERROR(fusion::ProcessScene(dir, process_options).status());
    DON_ASSIGN_OR_RETURN(*result, fusion::testing::EvaluateScene(dir, options.eval_stride));
    return absl::OkStatus();
  };
  DON_RETURN_IF_ERROR(
      scan_and_evaluate("nominal", &comparison.nominal, &comparison.nominal_frames));

  // Calibrate: the board alone at the workspace centre (2 cm off and turned 8 degrees from the
  // guess), then the objects back.
  RobotCalibrationOptions calibration_options;
  calibration_options.views.num_views = options.views;
  const Eigen::Vector3d centre_W = robot->world().workspace_centre_W();
  calibration_options.X_WB_guess = BoardLyingFlat_WB(calibration_options.board, centre_W);
  geometry::RigidTransform X_WO = geometry::RigidTransform::Identity();
  X_WO.linear() = Eigen::AngleAxisd(8 * kDeg, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  X_WO.translation() = centre_W + Eigen::Vector3d(0.015, -0.01, 0);
  {
    DON_ASSIGN_OR_RETURN(auto target, sim::ScopedChessboardTarget::Place(&robot->world(), X_WO));
    DON_ASSIGN_OR_RETURN(comparison.calibration,
                         CalibrateHandEyeWithRobot(*robot, calibration_options));
    DON_RETURN_IF_ERROR(target->Remove());
  }
  const geometry::RigidTransform& X_EC = comparison.calibration.hand_eye.X_EC;
  DON_RETURN_IF_ERROR(robot->SetHandEyeExtrinsics(X_EC));
  comparison.nominal_rotation_error_deg =
      geometry::RotationAngleBetween(comparison.X_EC_nominal, comparison.X_EC_true) / kDeg;
  comparison.nominal_translation_error_mm =
      geometry::TranslationBetween(comparison.X_EC_nominal, comparison.X_EC_true) * 1e3;
  comparison.calibrated_rotation_error_deg =
      geometry::RotationAngleBetween(X_EC, comparison.X_EC_true) / kDeg;
  comparison.calibrated_translation_error_mm =
      geometry::TranslationBetween(X_EC, comparison.X_EC_true) * 1e3;

  DON_RETURN_IF_ERROR(
      scan_and_evaluate("calibrated", &comparison.calibrated, &comparison.calibrated_frames));
  return comparison;
}

}  // namespace don::calib::testing
