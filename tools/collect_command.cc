// `don objects` and `don collect`: the simulator's object library and scene collection.

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <random>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "core/common/status_macros.h"
#include "core/robot/scan.h"
#include "core/robot/sim_robot.h"
#include "core/scene/scene_log.h"
#include "core/sim/ground_truth.h"
#include "core/sim/object_library.h"
#include "opencv2/imgproc.hpp"
#include "tools/commands.h"
#include "tools/flags.h"
#include "tools/progress.h"

namespace don::tools {
namespace fs = std::filesystem;

int ExitCodeFor(const absl::Status& status, const char* what) {
  if (status.ok()) return 0;
  std::fprintf(stderr, "don %s: %s\n", what, std::string(status.message()).c_str());
  switch (status.code()) {
    case absl::StatusCode::kInvalidArgument:
    case absl::StatusCode::kNotFound:
    case absl::StatusCode::kAlreadyExists:
    case absl::StatusCode::kOutOfRange:
      return 2;
    default:
      return 1;
  }
}

int RunObjects(int argc, char** argv) {
  auto flags = Flags::Parse(argc, argv, 2, {"category"}, {"textured"});
  if (!flags.ok()) return ExitCodeFor(flags.status(), "objects");
  auto library = sim::ObjectLibrary::Create();
  if (!library.ok()) return ExitCodeFor(library.status(), "objects");
  const std::string category = flags->String("category");
  const auto objects = category.empty() ? library->List() : library->ListCategory(category);
  for (const auto& info : objects) {
    if (flags->Has("textured") && !info.textured) continue;
    std::printf("%-28s %-8s %-8s %s\n", info.name.c_str(), info.category.c_str(),
                info.textured ? "textured" : "colour", info.source.c_str());
  }
  return 0;
}

namespace {

/// A contact sheet: for a few frames, RGB | depth colour map | ground-truth object mask.
absl::Status WriteContactSheet(const scene::SceneLog& log, const fs::path& path) {
  const std::vector<int> indices = log.FrameIndices();
  if (indices.empty()) return absl::FailedPreconditionError("scene has no frames");
  const int rows = std::min<int>(4, indices.size());
  const int tile_w = 320, tile_h = 240;
  cv::Mat sheet(rows * tile_h, 3 * tile_w, CV_8UC3, cv::Scalar(0, 0, 0));
  for (int r = 0; r < rows; ++r) {
    const int index = indices[(indices.size() - 1) * r / std::max(1, rows - 1)];
    DON_ASSIGN_OR_RETURN(cv::Mat rgb, log.ReadRgb(index));
    DON_ASSIGN_OR_RETURN(cv::Mat depth, log.ReadDepthMm(index));
    DON_ASSIGN_OR_RETURN(sim::GroundTruthFrame truth,
                         sim::ReadGroundTruthFrame(log.ground_truth_dir(), index));
    cv::Mat tile;
    cv::resize(rgb, tile, cv::Size(tile_w, tile_h), 0, 0, cv::INTER_AREA);
    tile.copyTo(sheet(cv::Rect(0, r * tile_h, tile_w, tile_h)));
    // Depth: 0.3 m .. 1.2 m mapped onto a colour map; invalid pixels black.
    cv::Mat depth8, coloured;
    depth.convertTo(depth8, CV_8U, 255.0 / 900.0, -300.0 * 255.0 / 900.0);
    cv::applyColorMap(depth8, coloured, cv::COLORMAP_TURBO);
    cv::cvtColor(coloured, coloured, cv::COLOR_BGR2RGB);
    coloured.setTo(cv::Scalar(0, 0, 0), depth == 0);
    cv::resize(coloured, tile, cv::Size(tile_w, tile_h), 0, 0, cv::INTER_NEAREST);
    tile.copyTo(sheet(cv::Rect(tile_w, r * tile_h, tile_w, tile_h)));
    cv::Mat overlay = rgb.clone();
    overlay.setTo(cv::Scalar(255, 40, 40), truth.instance > 0);
    cv::addWeighted(rgb, 0.45, overlay, 0.55, 0, overlay);
    cv::resize(overlay, tile, cv::Size(tile_w, tile_h), 0, 0, cv::INTER_AREA);
    tile.copyTo(sheet(cv::Rect(2 * tile_w, r * tile_h, tile_w, tile_h)));
    cv::putText(sheet, absl::StrCat("frame ", index), cv::Point(6, r * tile_h + 18),
                cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
  }
  cv::putText(sheet, "rgb", cv::Point(tile_w - 40, 18), cv::FONT_HERSHEY_SIMPLEX, 0.5,
              cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
  cv::putText(sheet, "depth (raw sensor)", cv::Point(2 * tile_w - 160, 18),
              cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
  cv::putText(sheet, "object mask (sim ground truth)", cv::Point(3 * tile_w - 260, 18),
              cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
  return scene::WriteImage(path, sheet);
}

absl::Status Collect(const Flags& flags) {
  const std::string out = flags.String("out");
  if (out.empty()) return absl::InvalidArgumentError("--out DIR is required");
  const std::vector<std::string> names = flags.List("objects");
  if (names.empty()) {
    return absl::InvalidArgumentError("--objects A[,B...] is required (see `don objects`)");
  }
  DON_ASSIGN_OR_RETURN(const int scenes, flags.Int("scenes", 4, 1, 1000));
  DON_ASSIGN_OR_RETURN(const int per_scene,
                       flags.Int("objects-per-scene", static_cast<int>(names.size()), 1, 8));
  DON_ASSIGN_OR_RETURN(const double deformation, flags.Double("deformation", 0.6, 0.0, 1.0));
  DON_ASSIGN_OR_RETURN(const double duration_s, flags.Double("duration-s", 70.0, 0.1, 600.0));
  DON_ASSIGN_OR_RETURN(const int seed, flags.Int("seed", 1, 0, 1 << 30));
  if (per_scene > static_cast<int>(names.size())) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "--objects-per-scene=%d exceeds the %d objects given", per_scene, names.size()));
  }

  DON_ASSIGN_OR_RETURN(sim::ObjectLibrary library, sim::ObjectLibrary::Create());
  std::vector<std::shared_ptr<const sim::ObjectModel>> models;
  for (const std::string& name : names) {
    DON_ASSIGN_OR_RETURN(auto model, library.Load(name));
    models.push_back(model);
  }
  std::error_code error;
  fs::create_directories(out, error);
  if (error || !fs::is_directory(out)) {
    return absl::PermissionDeniedError(absl::StrCat("cannot create output folder ", out, ": ",
                                                    error ? error.message() : "not a folder"));
  }
  for (int s = 0; s < scenes; ++s) {
    if (fs::exists(fs::path(out) / absl::StrFormat("scene_%03d", s) / "processed")) {
      return absl::AlreadyExistsError(absl::StrFormat(
          "%s already holds scene_%03d; choose an empty --out folder", out, s));
    }
  }

  DON_ASSIGN_OR_RETURN(std::unique_ptr<sim::SimWorld> world, sim::SimWorld::Create());
  robot::SimRobotOptions robot_options;
  robot_options.seed = static_cast<uint32_t>(seed);
  DON_ASSIGN_OR_RETURN(std::unique_ptr<robot::SimRobot> robot,
                       robot::SimRobot::Create(std::move(world), robot_options));
  std::mt19937 rng(static_cast<uint32_t>(seed));
  for (int s = 0; s < scenes; ++s) {
    const auto start = std::chrono::steady_clock::now();
    // Choose this scene's objects, arrange and deform them, change the light.
    std::vector<std::shared_ptr<const sim::ObjectModel>> chosen = models;
    std::shuffle(chosen.begin(), chosen.end(), rng);
    chosen.resize(per_scene);
    sim::SimWorld& world_ref = robot->world();
    DON_RETURN_IF_ERROR(world_ref.PlaceRandomly(chosen, deformation, &rng));
    world_ref.set_lighting(sim::SimWorld::RandomLighting(&rng));
    DON_RETURN_IF_ERROR(world_ref.Commit());

    sim::ScanTrajectoryOptions trajectory_options;
    trajectory_options.duration_s = duration_s;
    trajectory_options.target_W = world_ref.workspace_centre_W();
    const auto trajectory = sim::MakeScanTrajectory(trajectory_options, &rng);

    const fs::path scene_dir = fs::path(out) / absl::StrFormat("scene_%03d", s);
    DON_ASSIGN_OR_RETURN(scene::SceneLog log, scene::SceneLog::Create(scene_dir, robot->camera()));
    DON_RETURN_IF_ERROR(world_ref.WriteDescription(log.ground_truth_dir() / "world.yaml"));
    ProgressBar bar(absl::StrFormat("scene %d/%d", s + 1, scenes));
    DON_ASSIGN_OR_RETURN(
        robot::ScanSummary summary,
        robot::ScanScene(*robot, trajectory, {}, &log,
                         [&](int index, const robot::RgbdFrame&, int done, int total) {
                           bar.Update(done, total, "frames");
                           return sim::WriteGroundTruthFrame(log.ground_truth_dir(), index,
                                                             robot->last_ground_truth());
                         }));
    bar.Finish();
    DON_RETURN_IF_ERROR(WriteContactSheet(log, scene_dir / "contact_sheet.png"));
    std::vector<std::string> placed;
    for (const auto& object : world_ref.objects()) {
      placed.push_back(absl::StrCat(object.model->name, " (", object.deformation.DebugString(), ")"));
    }
    const double seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    std::printf("%s: %d of %d trajectory poses kept, %.1f s; objects: %s\n",
                scene_dir.string().c_str(), summary.kept_frames, summary.trajectory_poses,
                seconds, absl::StrJoin(placed, ", ").c_str());
    std::printf("RESULT scene=%s kept_frames=%d trajectory_poses=%d seconds=%.2f\n",
                scene_dir.filename().string().c_str(), summary.kept_frames,
                summary.trajectory_poses, seconds);
  }
  return absl::OkStatus();
}

}  // namespace

int RunCollect(int argc, char** argv) {
  auto flags = Flags::Parse(argc, argv, 2,
                            {"out", "objects", "scenes", "objects-per-scene", "deformation",
                             "duration-s", "seed"});
  if (!flags.ok()) return ExitCodeFor(flags.status(), "collect");
  return ExitCodeFor(Collect(*flags), "collect");
}

}  // namespace don::tools
