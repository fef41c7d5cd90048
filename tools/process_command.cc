// `don process`: TSDF fusion, rendered depth and object masks for collected scenes.
//
//   don process --scene DIR [--voxel-mm 3] [--truncation-voxels T] [--force] [--no-overview]
//   don process --scenes-root DIR ...     every scene folder (one holding processed/) below DIR
//   don process ... [--workspace-centre X,Y,Z] [--up X,Y,Z] [--workspace-radius-m 0.55]
// Without --workspace-centre the workspace is the scan's gaze point; without --up the table's
// up comes from the data (core/fusion/workspace.h), so scenes in any world frame process.

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"

#include "absl/strings/str_format.h"
#include "core/common/status_macros.h"
#include "core/fusion/scene_processor.h"
#include "tools/commands.h"
#include "tools/flags.h"
#include "tools/progress.h"

namespace don::tools {
namespace fs = std::filesystem;
namespace {

absl::StatusOr<std::vector<fs::path>> FindScenes(const fs::path& root) {
  std::error_code error;
  if (!fs::is_directory(root, error)) {
    return absl::NotFoundError(absl::StrFormat("--scenes-root %s is not a folder", root.string()));
  }
  std::vector<fs::path> scenes;
  if (fs::is_directory(root / "processed" / "images")) scenes.push_back(root);
  for (auto it = fs::recursive_directory_iterator(root, error);
       !error && it != fs::recursive_directory_iterator(); it.increment(error)) {
    if (!it->is_directory()) continue;
    if (it->path().filename() == "processed") {
      it.disable_recursion_pending();
      continue;
    }
    if (fs::is_directory(it->path() / "processed" / "images")) {
      scenes.push_back(it->path());
      it.disable_recursion_pending();
    }
  }
  std::sort(scenes.begin(), scenes.end());
  scenes.erase(std::unique(scenes.begin(), scenes.end()), scenes.end());
  if (scenes.empty()) {
    return absl::NotFoundError(absl::StrFormat(
        "no scene (a folder holding processed/images) below %s", root.string()));
  }
  return scenes;
}

// "X,Y,Z" of --name into `out`; unset when the flag is absent.
absl::Status Vector3Flag(const Flags& flags, const std::string& name,
                         std::optional<Eigen::Vector3d>* out) {
  if (!flags.Has(name)) return absl::OkStatus();
  const std::vector<std::string> parts = flags.List(name);
  Eigen::Vector3d value;
  bool ok = parts.size() == 3;
  for (int i = 0; ok && i < 3; ++i) ok = absl::SimpleAtod(parts[i], &value[i]);
  if (!ok) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "--%s \"%s\" must be X,Y,Z in metres (the scene's world frame)", name,
        flags.String(name)));
  }
  *out = value;
  return absl::OkStatus();
}

absl::Status Process(const Flags& flags) {
  const std::string scene = flags.String("scene"), root = flags.String("scenes-root");
  if (scene.empty() == root.empty()) {
    return absl::InvalidArgumentError("give exactly one of --scene DIR or --scenes-root DIR");
  }
  fusion::ProcessOptions options;
  DON_ASSIGN_OR_RETURN(const double voxel_mm,
                       flags.Double("voxel-mm", 1e3 * options.fusion.voxel_size_m, 0.5, 50.0));
  options.fusion.voxel_size_m = voxel_mm * 1e-3;
  DON_ASSIGN_OR_RETURN(options.fusion.truncation_voxels,
                       flags.Double("truncation-voxels", options.fusion.truncation_voxels, 1.0,
                                    20.0));
  DON_ASSIGN_OR_RETURN(const int threads, flags.Int("threads", options.num_threads, 1, 64));
  options.num_threads = threads;
  options.force = flags.Has("force");
  options.write_overview = !flags.Has("no-overview");
  DON_RETURN_IF_ERROR(Vector3Flag(flags, "workspace-centre", &options.workspace.centre_W));
  DON_RETURN_IF_ERROR(Vector3Flag(flags, "up", &options.workspace.up_W));
  DON_ASSIGN_OR_RETURN(options.workspace.radius_m,
                       flags.Double("workspace-radius-m", options.workspace.radius_m, 0.05, 5.0));
  {
    const absl::Status valid = fusion::ValidateWorkspaceOptions(options.workspace);
    if (!valid.ok()) {
      return absl::InvalidArgumentError(
          absl::StrCat("--workspace-centre / --up / --workspace-radius-m: ", valid.message()));
    }
  }
  std::vector<fs::path> scenes;
  if (!scene.empty()) {
    scenes.push_back(scene);
  } else {
    DON_ASSIGN_OR_RETURN(scenes, FindScenes(root));
  }
  int failed = 0;
  absl::Status first_error;
  for (size_t s = 0; s < scenes.size(); ++s) {
    const std::string name = scenes[s].filename().string();
    ProgressBar fusion_bar(absl::StrFormat("%s fusion", name));
    ProgressBar render_bar(absl::StrFormat("%s render", name));
    const std::string* last_step = nullptr;
    static const std::string kFusion = "fusion", kRender = "render";
    auto report = fusion::ProcessScene(scenes[s], options, [&](const char* step, int done,
                                                                 int total) {
      const bool is_fusion = kFusion == step;
      if (last_step == &kFusion && !is_fusion) fusion_bar.Finish();
      last_step = is_fusion ? &kFusion : &kRender;
      (is_fusion ? fusion_bar : render_bar).Update(done, total, "frames");
    });
    if (last_step) (last_step == &kFusion ? fusion_bar : render_bar).Finish();
    if (!report.ok()) {
      std::fprintf(stderr, "don process: %s: %s\n", scenes[s].string().c_str(),
                   std::string(report.status().message()).c_str());
      std::printf("RESULT scene=%s status=error\n", name.c_str());
      if (first_error.ok()) first_error = report.status();
      ++failed;
      continue;
    }
    std::printf(
        "%s: %d frames, mesh %lld vertices / %lld triangles, %d object(s), %d frame(s) with no "
        "object in view\n"
        "  fusion %.2f s%s, change detection %.2f s, render depth+masks %.2f s%s, overview %.2f "
        "s%s, total %.2f s\n",
        scenes[s].string().c_str(), report->frames,
        static_cast<long long>(report->mesh_vertices),
        static_cast<long long>(report->mesh_triangles), report->objects,
        report->frames_with_empty_mask, report->fusion_seconds,
        report->fusion_skipped ? " (up to date, skipped)" : "", report->change_detection_seconds,
        report->render_seconds, report->render_skipped ? " (up to date, skipped)" : "",
        report->overview_seconds, report->overview_skipped ? " (skipped)" : "",
        report->total_seconds);
    std::printf("  workspace: %s\n", report->workspace.Describe().c_str());
    std::printf(
        "RESULT scene=%s frames=%d objects=%d fusion_s=%.2f change_detection_s=%.2f "
        "render_s=%.2f overview_s=%.2f total_s=%.2f fusion_skipped=%d render_skipped=%d\n",
        name.c_str(), report->frames, report->objects, report->fusion_seconds,
        report->change_detection_seconds, report->render_seconds, report->overview_seconds,
        report->total_seconds, report->fusion_skipped, report->render_skipped);
    std::fflush(stdout);
  }
  if (failed > 0 && scenes.size() > 1) {
    return absl::Status(first_error.code(),
                        absl::StrFormat("%d of %d scenes failed; first: %s", failed,
                                        scenes.size(), first_error.message()));
  }
  return first_error;
}

}  // namespace

Command ProcessCommand() {
  const fusion::ProcessOptions defaults;
  return {
      "process",
      "--scene DIR | --scenes-root DIR",
      "fusion, rendered depth and object masks of collected scenes",
      {{"scene", "DIR", "", "one scene folder (this or --scenes-root is required)"},
       {"scenes-root", "DIR", "",
        "every scene folder (one holding processed/) below DIR; this or --scene is required"},
       {"voxel-mm", "MM", absl::StrCat(1e3 * defaults.fusion.voxel_size_m), "TSDF voxel, 0.5..50"},
       {"truncation-voxels", "T", absl::StrCat(defaults.fusion.truncation_voxels),
        "TSDF truncation in voxels, 1..20"},
       {"threads", "N", absl::StrCat(defaults.num_threads), "ray-casting threads, 1..64"},
       {"force", "", "", "rerun every step even when its outputs are up to date"},
       {"no-overview", "", "", "do not write fusion_overview.png"},
       {"workspace-centre", "X,Y,Z", "the scan's gaze point",
        "where the object is, metres, the scene's world frame"},
       {"up", "X,Y,Z", "found from the data", "the table's up direction, the scene's world frame"},
       {"workspace-radius-m", "M", absl::StrCat(defaults.workspace.radius_m),
        "fusion and the object search stay within this of the centre, 0.05..5"}},
      Process};
}

}  // namespace don::tools
