// Fusion benchmark: the same frames fused with the project's path (Open3D's ScalableTSDFVolume
// fed only the depth inside the workspace bounds and off depth discontinuities, see
// core/fusion/tsdf_fusion.h; the filter's cost is timed with it) and with plain
// Open3D ScalableTSDFVolume (every depth pixel up to the depth limit), same voxel size and
// truncation, in one run. Frames are decoded into memory first, so only integration is timed
// (plus mesh extraction, reported separately).
//
//   fusion_bench --scene DIR [--frames 300] [--voxel-mm 3] [--repeats 1]
//
// Ends with: RESULT fusion_ms_per_frame=... open3d_ms_per_frame=... ratio=...

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "core/fusion/tsdf_fusion.h"
#include "core/fusion/workspace.h"
#include "core/scene/scene_log.h"

namespace {

using Clock = std::chrono::steady_clock;

struct Timing {
  double integrate_ms_per_frame = 0;
  double extract_ms = 0;
  size_t triangles = 0;
};

Timing Fuse(const don::scene::SceneLog& log, const std::vector<cv::Mat>& depths,
            const std::vector<don::geometry::RigidTransform>& poses,
            const don::fusion::FusionOptions& options) {
  auto volume = don::fusion::TsdfVolume::Create(options).value();
  const auto start = Clock::now();
  for (size_t i = 0; i < depths.size(); ++i) {
    auto status = volume->Integrate(depths[i], cv::Mat(), log.camera(), poses[i]);
    if (!status.ok()) {
      std::fprintf(stderr, "integrate: %s\n", std::string(status.status().message()).c_str());
      std::exit(1);
    }
  }
  Timing timing;
  timing.integrate_ms_per_frame =
      std::chrono::duration<double, std::milli>(Clock::now() - start).count() / depths.size();
  const auto extract_start = Clock::now();
  auto mesh = volume->ExtractMesh().value();
  timing.extract_ms = std::chrono::duration<double, std::milli>(Clock::now() - extract_start).count();
  timing.triangles = mesh.triangles.size();
  return timing;
}

}  // namespace

int main(int argc, char** argv) {
  std::string scene;
  int max_frames = 300, repeats = 1;
  double voxel_mm = 3.0;
  for (int i = 1; i + 1 < argc; i += 2) {
    if (!std::strcmp(argv[i], "--scene")) scene = argv[i + 1];
    else if (!std::strcmp(argv[i], "--frames")) max_frames = std::atoi(argv[i + 1]);
    else if (!std::strcmp(argv[i], "--voxel-mm")) voxel_mm = std::atof(argv[i + 1]);
    else if (!std::strcmp(argv[i], "--repeats")) repeats = std::atoi(argv[i + 1]);
  }
  if (scene.empty()) {
    std::fprintf(stderr, "usage: fusion_bench --scene DIR [--frames N] [--voxel-mm MM] [--repeats R]\n");
    return 2;
  }
  auto log = don::scene::SceneLog::Open(scene);
  if (!log.ok()) {
    std::fprintf(stderr, "%s\n", std::string(log.status().message()).c_str());
    return 1;
  }
  std::vector<cv::Mat> depths;
  std::vector<don::geometry::RigidTransform> poses;
  for (int index : log->FrameIndices()) {
    if (static_cast<int>(depths.size()) >= max_frames) break;
    if (!log->HasImages(index)) continue;
    depths.push_back(log->ReadDepthMm(index).value());
    poses.push_back(log->X_WC(index).value());
  }
  if (depths.empty()) {
    std::fprintf(stderr, "no frames in %s\n", scene.c_str());
    return 1;
  }
  don::fusion::FusionOptions ours;
  ours.voxel_size_m = voxel_mm * 1e-3;
  // The project's path crops to the workspace that `don process` estimates from the scan.
  auto workspace = don::fusion::ResolveWorkspace(*log, don::fusion::WorkspaceOptions());
  if (!workspace.ok()) {
    std::fprintf(stderr, "%s\n", std::string(workspace.status().message()).c_str());
    return 1;
  }
  ours.workspace_W.centre_W = workspace->centre_W;
  ours.workspace_W.radius_m = workspace->radius_m;
  don::fusion::FusionOptions open3d = ours;
  open3d.bounds_W = don::fusion::BoxW();         // no crop: integrate everything, like plain
  open3d.workspace_W = don::fusion::SphereW();   // Open3D
  open3d.depth_edge_relative = 0;         // ... and no depth-discontinuity filter
  // Plain Open3D with its default OpenMP threads (all cores) and with one thread; the ratio is
  // taken against the faster of the two.
  open3d.open3d_threads = 0;
  don::fusion::FusionOptions open3d_one_thread = open3d;
  open3d_one_thread.open3d_threads = 1;
  std::printf("%zu frames %dx%d, voxel %.1f mm, truncation %.0f voxels, depth limit %.2f m\n",
              depths.size(), log->camera().width(), log->camera().height(), voxel_mm,
              ours.truncation_voxels, ours.max_depth_m);
  Timing best_ours, best_open3d;
  best_ours.integrate_ms_per_frame = best_open3d.integrate_ms_per_frame = 1e18;
  for (int r = 0; r < repeats; ++r) {
    // Alternate the order so that neither path always runs on a cold cache.
    const bool ours_first = r % 2 == 0;
    Timing a = Fuse(*log, depths, poses, ours_first ? ours : open3d);
    Timing b = Fuse(*log, depths, poses, ours_first ? open3d : ours);
    Timing& t_ours = ours_first ? a : b;
    Timing& t_open3d = ours_first ? b : a;
    std::printf("repeat %d: project path %.2f ms/frame (extract %.0f ms, %zu triangles); "
                "open3d %.2f ms/frame (extract %.0f ms, %zu triangles)\n",
                r, t_ours.integrate_ms_per_frame, t_ours.extract_ms, t_ours.triangles,
                t_open3d.integrate_ms_per_frame, t_open3d.extract_ms, t_open3d.triangles);
    Timing t_one = Fuse(*log, depths, poses, open3d_one_thread);
    std::printf("repeat %d: open3d with 1 OpenMP thread %.2f ms/frame\n", r,
                t_one.integrate_ms_per_frame);
    if (t_ours.integrate_ms_per_frame < best_ours.integrate_ms_per_frame) best_ours = t_ours;
    if (t_open3d.integrate_ms_per_frame < best_open3d.integrate_ms_per_frame) best_open3d = t_open3d;
    if (t_one.integrate_ms_per_frame < best_open3d.integrate_ms_per_frame) best_open3d = t_one;
  }
  std::printf("RESULT fusion_ms_per_frame=%.2f open3d_ms_per_frame=%.2f ratio=%.3f\n",
              best_ours.integrate_ms_per_frame, best_open3d.integrate_ms_per_frame,
              best_ours.integrate_ms_per_frame / best_open3d.integrate_ms_per_frame);
  return 0;
}
