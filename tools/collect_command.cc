// `don objects` and `don collect`: the simulator's object library and scene collection.

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <random>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "core/common/status_macros.h"
#include "core/sim_robot/collect.h"
#include "core/sim_robot/sim_robot.h"
#include "core/scene/scene_log.h"
#include "core/sim/contact_sheet.h"
#include "core/sim/object_library.h"
#include "tools/commands.h"
#include "tools/flags.h"
#include "tools/progress.h"

namespace don::tools {
namespace fs = std::filesystem;

namespace {

absl::Status ListObjects(const Flags& flags) {
  DON_ASSIGN_OR_RETURN(const sim::ObjectLibrary library, sim::ObjectLibrary::Create());
  const std::string category = flags.String("category");
  const auto objects = category.empty() ? library.List() : library.ListCategory(category);
  for (const auto& info : objects) {
    if (flags.Has("textured") && !info.textured) continue;
    std::printf("%-28s %-8s %-8s %s\n", info.name.c_str(), info.category.c_str(),
                info.textured ? "textured" : "colour", info.source.c_str());
  }
  return absl::OkStatus();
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
      return absl::AlreadyExistsError(
          absl::StrFormat("%s already holds scene_%03d; choose an empty --out folder", out, s));
    }
  }

  DON_ASSIGN_OR_RETURN(std::unique_ptr<sim::SimWorld> world, sim::SimWorld::Create());
  robot::SimRobotOptions robot_options;
  robot_options.seed = static_cast<uint32_t>(seed);
  DON_ASSIGN_OR_RETURN(std::unique_ptr<robot::SimRobot> robot,
                       robot::SimRobot::Create(std::move(world), robot_options));
  std::mt19937 rng(static_cast<uint32_t>(seed));
  robot::CollectSceneOptions collect_options;
  collect_options.objects_per_scene = per_scene;
  collect_options.deformation = deformation;
  collect_options.duration_s = duration_s;
  for (int s = 0; s < scenes; ++s) {
    const auto start = std::chrono::steady_clock::now();
    const fs::path scene_dir = fs::path(out) / absl::StrFormat("scene_%03d", s);
    DON_ASSIGN_OR_RETURN(scene::SceneLog log, scene::SceneLog::Create(scene_dir, robot->camera()));
    ProgressBar bar(absl::StrFormat("scene %d/%d", s + 1, scenes));
    DON_ASSIGN_OR_RETURN(
        robot::CollectedScene collected,
        robot::CollectScene(*robot, models, collect_options, &rng, &log, [&](int done, int total) {
          bar.Update(done, total, "frames");
          return absl::OkStatus();
        }));
    bar.Finish();
    DON_RETURN_IF_ERROR(sim::WriteContactSheet(log, scene_dir / "contact_sheet.png"));
    const robot::ScanSummary& summary = collected.scan;
    const double seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    std::printf("%s: %d of %d trajectory poses kept, %.1f s; objects: %s\n",
                scene_dir.string().c_str(), summary.kept_frames, summary.trajectory_poses, seconds,
                absl::StrJoin(collected.object_descriptions, ", ").c_str());
    std::printf("RESULT scene=%s kept_frames=%d trajectory_poses=%d seconds=%.2f\n",
                scene_dir.filename().string().c_str(), summary.kept_frames,
                summary.trajectory_poses, seconds);
  }
  return absl::OkStatus();
}

}  // namespace

Command ObjectsCommand() {
  return {"objects",
          "",
          "list the simulator's object library",
          {{"category", "C", "all", "only objects of this category (mug, shoe, ...)"},
           {"textured", "", "", "only objects with a texture"}},
          ListObjects};
}

Command CollectCommand() {
  return {"collect",
          "--out DIR --objects A,B",
          "scan scenes with the simulated robot",
          {{"out", "DIR", "", "output folder, one scene_NNN per scene (required)"},
           {"objects", "A,B", "", "object library names, see `don objects` (required)"},
           {"scenes", "N", "4", "scenes to scan, 1..1000"},
           {"objects-per-scene", "K", "all given", "objects on the table per scene, 1..8"},
           {"deformation", "S", "0.6", "deformation strength, 0 (rigid) .. 1"},
           {"duration-s", "S", "70", "scan length, seconds, 0.1..600"},
           {"seed", "N", "1", "seed of the robot and the arrangements"}},
          Collect};
}

}  // namespace don::tools
