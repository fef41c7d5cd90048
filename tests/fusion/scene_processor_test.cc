#include "core/fusion/scene_processor.h"

#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <random>
#include <string>

#include <unistd.h>

#include "Eigen/Geometry"
#include "absl/strings/str_split.h"
#include "core/robot/scan.h"
#include "core/sim_robot/sim_robot.h"
#include "core/sim/ground_truth.h"
#include "core/sim/object_library.h"
#include "tests/fusion/fusion_eval.h"

namespace don::fusion {
namespace {

namespace fs = std::filesystem;

// A small simulated scene: two objects (one textured shoe, one colour-only mug), a 320x240
// camera, a 3 s scan. Built once for the suite.
class SimSceneTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    // One folder per process: ctest runs each test in its own process, two at a time.
    dir_ = new fs::path(fs::temp_directory_path() /
                        ("don_fusion_sim_scene_" + std::to_string(::getpid())));
    fs::remove_all(*dir_);
    auto library = sim::ObjectLibrary::Create().value();
    std::vector<std::shared_ptr<const sim::ObjectModel>> models = {
        library.Load("sneakers").value(), library.Load("coffee_mug").value()};
    auto world = sim::SimWorld::Create().value();
    std::mt19937 rng(7);
    ASSERT_TRUE(world->PlaceRandomly(models, 0.3, &rng).ok());
    ASSERT_TRUE(world->Commit().ok());
    robot::SimRobotOptions options;
    options.camera = geometry::PinholeCamera::Carmine().Scaled(0.5);
    auto robot = robot::SimRobot::Create(std::move(world), options).value();
    robot::ScanTrajectoryOptions trajectory_options;
    trajectory_options.duration_s = 3;
    trajectory_options.target_W = robot->world().workspace_centre_W();
    const auto trajectory = robot::MakeScanTrajectory(trajectory_options, &rng);
    auto log = scene::SceneLog::Create(*dir_, robot->camera()).value();
    auto summary = robot::ScanScene(
        *robot, trajectory, {}, &log, [&](int index, const robot::RgbdFrame&, int, int) {
          return sim::WriteGroundTruthFrame(log.ground_truth_dir(), index,
                                            robot->last_ground_truth());
        });
    ASSERT_TRUE(summary.ok()) << summary.status();
  }
  static void TearDownTestSuite() {
    fs::remove_all(*dir_);
    delete dir_;
  }
  static fs::path* dir_;
};
fs::path* SimSceneTest::dir_ = nullptr;

TEST_F(SimSceneTest, RenderedDepthAndMasksMatchGroundTruth) {
  auto report = ProcessScene(*dir_, ProcessOptions());
  ASSERT_TRUE(report.ok()) << report.status();
  EXPECT_GE(report->objects, 2);  // the sneakers are a pair: 2 or 3 objects
  EXPECT_FALSE(report->fusion_skipped);
  EXPECT_TRUE(fs::exists(*dir_ / "processed" / "fusion_mesh.ply"));
  EXPECT_TRUE(fs::exists(*dir_ / "fusion_overview.png"));
  auto evaluation = testing::EvaluateScene(*dir_);
  ASSERT_TRUE(evaluation.ok()) << evaluation.status();
  std::printf("frames=%d depth median %.2f mm p95 %.2f mm missing %.4f; mask IoU median %.3f "
              "min %.3f; process %.1f s\n",
              evaluation->frames, evaluation->depth_median_abs_mm, evaluation->depth_p95_abs_mm,
              evaluation->depth_missing_fraction, evaluation->mask_median_iou,
              evaluation->mask_min_iou, report->total_seconds);
  // Looser than the full-size acceptance figures (2 mm / 6 mm / 0.90): half-size camera.
  EXPECT_LE(evaluation->depth_median_abs_mm, 3.0);
  EXPECT_LE(evaluation->depth_p95_abs_mm, 12.0);
  EXPECT_LE(evaluation->depth_missing_fraction, 0.02);
  EXPECT_GE(evaluation->mask_median_iou, 0.85);

  // A second run skips every step; the masks stay.
  auto again = ProcessScene(*dir_, ProcessOptions());
  ASSERT_TRUE(again.ok()) << again.status();
  EXPECT_TRUE(again->fusion_skipped);
  EXPECT_TRUE(again->render_skipped);
  EXPECT_TRUE(again->overview_skipped);
  EXPECT_EQ(again->objects, report->objects);
  scene::SceneLog log = scene::SceneLog::Open(*dir_).value();
  const int first = log.FrameIndices().front();
  EXPECT_TRUE(fs::exists(log.masks_dir() / (scene::FrameStem(first) + "_instance_mask.png")));
}

// The same scan with the world frame moved and rotated (poses only, as another lab's robot would
// report them): the workspace comes from the data, so the masks and the objects are the same.
TEST_F(SimSceneTest, MovingAndRotatingTheWorldFrameGivesTheSameMasks) {
  auto original = ProcessScene(*dir_, ProcessOptions());
  ASSERT_TRUE(original.ok()) << original.status();
  const fs::path moved = dir_->string() + "_moved";
  fs::remove_all(moved);
  fs::create_directories(moved / "processed");
  fs::copy(*dir_ / "processed" / "images", moved / "processed" / "images",
           fs::copy_options::recursive);
  // Per-pixel ground truth (object ids, true depth) is image-space: valid in any world frame.
  fs::copy(*dir_ / "ground_truth", moved / "ground_truth", fs::copy_options::recursive);
  // X_VW: W as seen from the lab's frame V, far from the old workspace and tilted.
  geometry::RigidTransform X_VW = geometry::RigidTransform::Identity();
  X_VW.linear() = (Eigen::AngleAxisd(2.1, Eigen::Vector3d(0.3, -0.8, 0.5).normalized()))
                      .toRotationMatrix();
  X_VW.translation() = Eigen::Vector3d(-1.7, 2.4, 0.9);
  const fs::path pose_path = moved / "processed" / "images" / "pose_data.yaml";
  auto records = scene::ReadPoseData(pose_path);
  ASSERT_TRUE(records.ok()) << records.status();
  for (scene::FrameRecord& record : *records) record.X_WC = X_VW * record.X_WC;
  ASSERT_TRUE(scene::WritePoseData(*records, pose_path).ok());

  auto report = ProcessScene(moved, ProcessOptions());
  ASSERT_TRUE(report.ok()) << report.status();
  EXPECT_EQ(report->objects, original->objects);
  EXPECT_LT((report->workspace.centre_W - X_VW * original->workspace.centre_W).norm(), 1e-6);
  scene::SceneLog a = scene::SceneLog::Open(*dir_).value();
  scene::SceneLog b = scene::SceneLog::Open(moved).value();
  double worst = 1, sum = 0;
  int frames = 0;
  for (int index : a.FrameIndices()) {
    if (!a.HasImages(index)) continue;
    const cv::Mat mask_a = a.ReadMask(index).value(), mask_b = b.ReadMask(index).value();
    const int both = cv::countNonZero(mask_a & mask_b), any = cv::countNonZero(mask_a | mask_b);
    const double iou = any == 0 ? 1.0 : static_cast<double>(both) / any;
    worst = std::min(worst, iou);
    sum += iou;
    ++frames;
  }
  ASSERT_GT(frames, 0);
  // Against the simulator's true masks, both are as good (the TSDF grid is axis-aligned in W,
  // so the moved scene's voxels cut the surfaces differently: the masks are not identical).
  auto truth_original = testing::EvaluateScene(*dir_);
  auto truth_moved = testing::EvaluateScene(moved);
  ASSERT_TRUE(truth_original.ok()) << truth_original.status();
  ASSERT_TRUE(truth_moved.ok()) << truth_moved.status();
  std::printf("moved world frame: %d frames; mask IoU to the original's masks mean %.4f min %.4f; "
              "to the true masks median %.4f (original %.4f), min %.4f (original %.4f)\n",
              frames, sum / frames, worst, truth_moved->mask_median_iou,
              truth_original->mask_median_iou, truth_moved->mask_min_iou,
              truth_original->mask_min_iou);
  EXPECT_NEAR(truth_moved->mask_median_iou, truth_original->mask_median_iou, 0.01);
  EXPECT_NEAR(truth_moved->depth_median_abs_mm, truth_original->depth_median_abs_mm, 0.5);
  EXPECT_GE(sum / frames, 0.95);
  fs::remove_all(moved);
}

// Evaluation of already collected scenes (full-size acceptance figures); runs only when
// DON_FUSION_EVAL_SCENES=dir1,dir2,... is set. Each scene is processed anew (force) with the
// default options, or with DON_FUSION_EVAL_VOXEL_MM, DON_FUSION_EVAL_TRUNCATION_VOXELS or
// DON_FUSION_EVAL_DEPTH_EDGE_RELATIVE when set;
// object pixels are the simulator's true object pixels (see fusion_eval.h).
TEST(FusionEvaluation, ScenesFromEnvironment) {
  const char* scenes = std::getenv("DON_FUSION_EVAL_SCENES");
  if (!scenes) GTEST_SKIP() << "set DON_FUSION_EVAL_SCENES to evaluate collected scenes";
  ProcessOptions options;
  options.force = std::getenv("DON_FUSION_EVAL_REUSE") == nullptr;  // set: keep up-to-date steps
  if (const char* voxel_mm = std::getenv("DON_FUSION_EVAL_VOXEL_MM")) {
    options.fusion.voxel_size_m = std::atof(voxel_mm) * 1e-3;
  }
  if (const char* truncation = std::getenv("DON_FUSION_EVAL_TRUNCATION_VOXELS")) {
    options.fusion.truncation_voxels = std::atof(truncation);
  }
  if (const char* edge = std::getenv("DON_FUSION_EVAL_DEPTH_EDGE_RELATIVE")) {
    options.fusion.depth_edge_relative = std::atof(edge);
  }
  for (const auto& scene : absl::StrSplit(scenes, ',', absl::SkipEmpty())) {
    auto report = ProcessScene(std::string(scene), options);
    ASSERT_TRUE(report.ok()) << report.status();
    auto evaluation = testing::EvaluateScene(std::string(scene));
    ASSERT_TRUE(evaluation.ok()) << evaluation.status();
    std::printf("RESULT scene=%s frames=%d objects=%d voxel_mm=%.2f truncation_voxels=%.2f "
                "depth_edge_relative=%.3f process_s=%.1f depth_median_mm=%.2f depth_p95_mm=%.2f "
                "depth_missing=%.4f iou_median=%.3f iou_min=%.3f\n",
                std::string(scene).c_str(), evaluation->frames, report->objects,
                options.fusion.voxel_size_m * 1e3, options.fusion.truncation_voxels,
                options.fusion.depth_edge_relative, report->total_seconds,
                evaluation->depth_median_abs_mm, evaluation->depth_p95_abs_mm,
                evaluation->depth_missing_fraction, evaluation->mask_median_iou,
                evaluation->mask_min_iou);
  }
}

// ---- Degenerate input: synthetic depth of planes -----------------------------------------------

// Depth (mm) of the plane n . p_W = offset seen by `camera` at X_WC; 0 where the ray misses.
cv::Mat PlaneDepthMm(const geometry::PinholeCamera& camera, const geometry::RigidTransform& X_WC,
                     const Eigen::Vector3d& n_W, double offset) {
  cv::Mat depth(camera.height(), camera.width(), CV_16UC1, cv::Scalar(0));
  for (int v = 0; v < camera.height(); ++v) {
    for (int u = 0; u < camera.width(); ++u) {
      const Eigen::Vector3d ray_W = X_WC.linear() * camera.Ray(Eigen::Vector2d(u, v));
      const double denominator = n_W.dot(ray_W);
      if (std::abs(denominator) < 1e-9) continue;
      const double z = (offset - n_W.dot(X_WC.translation())) / denominator;  // z_C (ray z = 1)
      if (z > 0.1 && z < 1.4) depth.at<uint16_t>(v, u) = static_cast<uint16_t>(z * 1000 + 0.5);
    }
  }
  return depth;
}

class DegenerateSceneTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("don_fusion_degenerate_" + std::to_string(::getpid()) + "_" +
            std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()));
    fs::remove_all(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  // Writes frames looking from `eyes` at `targets`, the depth from the plane (n, offset).
  void WriteScene(const std::vector<Eigen::Vector3d>& eyes,
                  const std::vector<Eigen::Vector3d>& targets, const Eigen::Vector3d& n_W,
                  double offset, bool zero_depth = false) {
    auto log = scene::SceneLog::Create(dir_, camera_).value();
    for (size_t i = 0; i < eyes.size(); ++i) {
      const auto X_WC = geometry::LookAt(eyes[i], targets[i], Eigen::Vector3d::UnitX());
      cv::Mat depth = zero_depth ? cv::Mat(camera_.height(), camera_.width(), CV_16UC1,
                                           cv::Scalar(0))
                                 : PlaneDepthMm(camera_, X_WC, n_W, offset);
      cv::Mat rgb(camera_.height(), camera_.width(), CV_8UC3, cv::Scalar(120, 100, 80));
      ASSERT_TRUE(log.WriteFrame(static_cast<int>(i), rgb, depth, X_WC, 1000 * i).ok());
    }
    ASSERT_TRUE(log.Flush().ok());
  }
  // Cameras 0.5 m above the workspace centre, looking down, a few cm apart.
  void WriteTableOnlyScene(int frames, bool zero_depth = false) {
    std::vector<Eigen::Vector3d> eyes, targets;
    for (int i = 0; i < frames; ++i) {
      eyes.emplace_back(0.55 + 0.03 * i, -0.05 + 0.02 * i, 0.5);
      targets.emplace_back(0.6, 0.0, 0.0);
    }
    WriteScene(eyes, targets, Eigen::Vector3d::UnitZ(), 0.0, zero_depth);
  }
  absl::Status Process(const WorkspaceOptions& workspace = {}) {
    ProcessOptions options;
    options.workspace = workspace;
    return ProcessScene(dir_, options).status();
  }
  static void ExpectError(const absl::Status& status, const std::string& words) {
    EXPECT_EQ(status.code(), absl::StatusCode::kFailedPrecondition) << status;
    EXPECT_NE(status.message().find(words), std::string::npos) << status;
  }

  fs::path dir_;
  geometry::PinholeCamera camera_ = geometry::PinholeCamera::Carmine().Scaled(0.25);
};

TEST_F(DegenerateSceneTest, EmptyScene) {
  auto log = scene::SceneLog::Create(dir_, camera_).value();
  ASSERT_TRUE(log.Flush().ok());
  ExpectError(Process(), "no frames");
}

TEST_F(DegenerateSceneTest, SingleFrame) {
  WriteTableOnlyScene(1);
  ExpectError(Process(), "1 frame(s) with images");
}

TEST_F(DegenerateSceneTest, AllDepthMissing) {
  WriteTableOnlyScene(6, /*zero_depth=*/true);
  ExpectError(Process(), "none of its 6 frames has valid depth");
}

TEST_F(DegenerateSceneTest, TableButNoObject) {
  WriteTableOnlyScene(6);
  ExpectError(Process(), "no object found");
  // No silently empty masks were written.
  EXPECT_FALSE(fs::exists(dir_ / "processed" / "image_masks" / "000000_mask.png"));
}

TEST_F(DegenerateSceneTest, NoTableInView) {
  // A vertical wall at x = 0.9 seen from x = 0.4.
  std::vector<Eigen::Vector3d> eyes, targets;
  for (int i = 0; i < 6; ++i) {
    eyes.emplace_back(0.4, -0.05 + 0.02 * i, 0.2);
    targets.emplace_back(0.9, 0.0, 0.2);
  }
  WriteScene(eyes, targets, Eigen::Vector3d::UnitX(), 0.9);
  // With the world's up known, a wall is no table.
  WorkspaceOptions up;
  up.up_W = Eigen::Vector3d::UnitZ();
  ExpectError(Process(up), "no table in view");
  // Without it, the data alone cannot tell a wall from a table seen from above: it is taken as
  // the table, with nothing on it.
  ExpectError(Process(), "no object found");
}

TEST_F(DegenerateSceneTest, ParallelViewsNeedAWorkspaceCentre) {
  std::vector<Eigen::Vector3d> eyes, targets;
  for (int i = 0; i < 6; ++i) {
    eyes.emplace_back(0.55 + 0.03 * i, 0.0, 0.5);
    targets.emplace_back(0.55 + 0.03 * i, 0.0, 0.0);
  }
  WriteScene(eyes, targets, Eigen::Vector3d::UnitZ(), 0.0);
  ExpectError(Process(), "--workspace-centre");
  WorkspaceOptions given;
  given.centre_W = Eigen::Vector3d(0.6, 0.0, 0.0);
  ExpectError(Process(given), "no object found");
}

TEST_F(DegenerateSceneTest, PosesThatNeverOverlap) {
  // Cameras 12 cm above the table, 30 cm apart: their footprints (+-6 cm) never meet.
  std::vector<Eigen::Vector3d> eyes, targets;
  for (const auto& xy : {Eigen::Vector2d(0.3, -0.3), Eigen::Vector2d(0.3, 0.3),
                         Eigen::Vector2d(0.9, -0.3), Eigen::Vector2d(0.9, 0.3)}) {
    eyes.emplace_back(xy.x(), xy.y(), 0.12);
    targets.emplace_back(xy.x(), xy.y(), 0.0);
  }
  WriteScene(eyes, targets, Eigen::Vector3d::UnitZ(), 0.0);
  WorkspaceOptions given;  // parallel views have no gaze point
  given.centre_W = Eigen::Vector3d(0.6, 0.0, 0.0);
  ExpectError(Process(given), "never overlap");
}

// ---- The depth-discontinuity filter ------------------------------------------------------------

// Integrated pixel counts of one 640x480 frame: a step edge loses exactly the two columns beside
// the step, a plane tilted 60 degrees (a 4 mm span in 3x3 at 0.6 m) loses nothing, and with the
// filter off nothing is dropped.
TEST(DepthEdgeFilter, DropsPixelsBesideDepthJumpsOnly) {
  const geometry::PinholeCamera camera = geometry::PinholeCamera::Carmine();
  const int w = camera.width(), h = camera.height();
  const geometry::RigidTransform X_WC = geometry::LookAt(
      Eigen::Vector3d(0.6, 0.0, 0.6), Eigen::Vector3d(0.6, 0.0, 0.0), Eigen::Vector3d::UnitX());
  cv::Mat step(h, w, CV_16UC1, cv::Scalar(600));
  step.colRange(w / 2, w).setTo(cv::Scalar(500));  // a 10 cm box edge: 100 mm > 2% of depth
  // A plane through (0.6, 0, 0) tilted 60 degrees about the camera's y axis.
  const Eigen::Vector3d n_W =
      X_WC.linear() * Eigen::Vector3d(std::sin(M_PI / 3), 0, -std::cos(M_PI / 3));
  cv::Mat tilted = PlaneDepthMm(camera, X_WC, n_W, n_W.dot(Eigen::Vector3d(0.6, 0.0, 0.0)));
  const int tilted_valid = cv::countNonZero(tilted);
  ASSERT_GT(tilted_valid, w * h / 4);
  // (Its far end beyond 1.4 m is 0 in the image: missing depth is no jump.)
  FusionOptions options;
  options.bounds_W = BoxW();  // integrate everything
  ASSERT_GT(options.depth_edge_relative, 0) << "the filter is on by default";
  auto count = [&](const FusionOptions& o, const cv::Mat& depth) {
    auto volume = TsdfVolume::Create(o).value();
    return volume->Integrate(depth, cv::Mat(), camera, X_WC).value();
  };
  EXPECT_EQ(count(options, step), w * h - 2 * h);
  EXPECT_EQ(count(options, tilted), tilted_valid);
  FusionOptions off = options;
  off.depth_edge_relative = 0;
  EXPECT_EQ(count(off, step), w * h);
}

}  // namespace
}  // namespace don::fusion
