#pragma once
// Processing a scene log end to end: the workspace from the scan -> TSDF fusion -> change
// detection -> rendered depth and object masks for every frame -> an overview image. What
// `don process` and the server's ProcessScene run. Nothing depends on how the lab chose the
// world frame W: the workspace is the scan's gaze point and the table's up comes from the data
// (workspace.h, change_detection.h), unless the caller overrides them.
//
// Outputs (DON layout, see scene/scene_log.h):
//   processed/fusion_mesh.ply                        reconstruction (W, metres)
//   processed/rendered_images/NNNNNN_depth.png       uint16 z-depth in mm from the mesh, 0 = none
//   processed/image_masks/NNNNNN_mask.png            uint8 0/1, any detected object
//   processed/image_masks/NNNNNN_instance_mask.png   uint8 object id 1..N (only when N >= 2)
//   processed/change_detection.yaml                  table plane and objects (written last)
//   <scene>/fusion_overview.png                      mask overlays and rendered depth
//
// Idempotent: a step is skipped when its outputs exist and are newer than its inputs (mesh newer
// than pose_data.yaml; change_detection.yaml newer than the mesh and every frame's mask and
// rendered depth present; overview newer than change_detection.yaml). `force` reruns all.
// Never reads the simulator's ground_truth/ folder.
//
// Thread safety: one call per scene at a time (it writes the scene's files).

#include <filesystem>
#include <functional>
#include <string>

#include "absl/status/statusor.h"
#include "core/fusion/change_detection.h"
#include "core/fusion/tsdf_fusion.h"
#include "core/fusion/workspace.h"

namespace don::fusion {

struct ProcessOptions {
  /// Where the object is: estimated from the scan unless overridden (see workspace.h). It sets
  /// `fusion.workspace_W` and the change detection's centre, radius, up and cameras.
  WorkspaceOptions workspace;
  FusionOptions fusion;
  ChangeDetectionOptions change_detection;
  int num_threads = 2;  ///< ray-casting threads
  bool force = false;   ///< rerun every step even when its outputs are up to date
  bool write_overview = true;
  int overview_frames = 4;
};

struct ProcessReport {
  std::string scene;
  int frames = 0;              ///< frames with images
  int frames_fused = 0;
  int objects = 0;
  int frames_with_empty_mask = 0;
  int64_t mesh_vertices = 0, mesh_triangles = 0;
  double fusion_seconds = 0, change_detection_seconds = 0, render_seconds = 0,
         overview_seconds = 0, total_seconds = 0;
  bool fusion_skipped = false, render_skipped = false, overview_skipped = false;
  Workspace workspace;                              ///< what was searched
  Eigen::Vector3d table_normal_W = Eigen::Vector3d::Zero();  ///< zero when not rerun
  double table_offset = 0;
};

/// Called with a step name ("fusion", "render"), the units done and the total.
using ProcessProgress = std::function<void(const char* step, int done, int total)>;

/// Processes one scene folder (the folder that contains `processed/`). Errors name the problem:
/// see FuseScene() and DetectObjects() for the degenerate inputs they reject.
absl::StatusOr<ProcessReport> ProcessScene(const std::filesystem::path& scene_dir,
                                           const ProcessOptions& options,
                                           const ProcessProgress& progress = nullptr);

}  // namespace don::fusion
