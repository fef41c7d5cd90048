#pragma once
// TSDF fusion of a scene's raw depth frames into a triangle mesh (paper appendix B: "fuse the
// depth images into a TSDF volume and extract a mesh").
//
// What it is for: the reconstruction that rendered depth, object masks and correspondences are
// computed from. The kernel is Open3D's legacy `pipelines::integration::ScalableTSDFVolume`
// (Curless & Levoy 1996 weighted signed-distance averaging in sparse 16^3 voxel blocks, marching
// cubes extraction). Open3D stays inside the .cc file.
//
// Conventions written down once (where our types meet Open3D's):
// - Poses: we hold X_WC (camera C in world W). Open3D's `extrinsic` is world-to-camera, i.e.
//   X_CW = X_WC.inverse(); passing X_WC would silently mirror the reconstruction.
// - Intrinsics: Open3D's PinholeCameraIntrinsic has no distortion; a distorted depth image is
//   first remapped (nearest neighbour) onto the undistorted camera with the same K.
// - Depth: our images are CV_16UC1 millimetres (0 = invalid); Open3D gets float metres
//   (depth_scale 1000), with depth beyond `max_depth_m` set to 0.
// - The mesh is in W, metres, like the DON dataset's fusion_mesh.ply.
//
// The project's path differs from plain Open3D in two ways, both before integration: depth
// pixels whose 3D point falls outside the workspace (`workspace_W`, a ball around the scan's
// gaze point that ProcessScene sets, see workspace.h; and/or an explicit box `bounds_W`) are
// dropped, so the far table and the room are never integrated (faster, see
// bench/fusion_bench.cc); and pixels on depth discontinuities are dropped (more accurate
// silhouettes and thin parts, see `depth_edge_relative` and docs/results.md, "Reconstruction").
//
// Thread safety: a TsdfVolume is not thread-safe; Open3D uses OpenMP threads inside Integrate.

#include <functional>
#include <memory>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/geometry/camera.h"
#include "core/geometry/rigid_transform.h"
#include "core/scene/ply_io.h"
#include "core/scene/scene_log.h"
#include "opencv2/core.hpp"

namespace don::fusion {

/// An axis-aligned box in W, metres.
struct BoxW {
  Eigen::Vector3d min_W = Eigen::Vector3d::Zero();
  Eigen::Vector3d max_W = Eigen::Vector3d::Zero();
  bool Contains(const Eigen::Vector3d& p_W) const {
    return (p_W.array() >= min_W.array()).all() && (p_W.array() <= max_W.array()).all();
  }
  bool IsEmpty() const { return !(max_W.array() > min_W.array()).all(); }
};

/// A ball in W, metres (radius <= 0: empty, i.e. no crop).
struct SphereW {
  Eigen::Vector3d centre_W = Eigen::Vector3d::Zero();
  double radius_m = 0;
  bool Contains(const Eigen::Vector3d& p_W) const {
    return (p_W - centre_W).squaredNorm() <= radius_m * radius_m;
  }
  bool IsEmpty() const { return !(radius_m > 0); }
};

struct FusionOptions {
  double voxel_size_m = 0.003;
  /// Truncation distance of the signed distance, in voxels.
  double truncation_voxels = 3.0;
  /// Depth beyond this is ignored (sensor noise grows with depth), metres.
  double max_depth_m = 1.5;
  /// Depth-discontinuity filter: a pixel is not integrated when the valid depths in its
  /// (2 r + 1)^2 neighbourhood (r = depth_edge_radius_px) span more than
  /// depth_edge_relative * its own depth (0 = off). Such pixels sit on silhouettes, where a real
  /// sensor writes mixed ("flying") depth and where a voxel's nearest-pixel projection lands on
  /// the wrong side of the edge, and on surfaces seen at grazing angles, whose projective
  /// distances are least accurate. Other views see the same surface away from its edges.
  double depth_edge_relative = 0.02;
  int depth_edge_radius_px = 1;
  /// Depth whose 3D point falls outside this box, or outside `workspace_W`, is not integrated.
  /// Both empty (the default) integrates everything, like plain Open3D; ProcessScene sets
  /// `workspace_W` from the scan (see workspace.h).
  BoxW bounds_W;
  SphereW workspace_W;
  bool Keeps(const Eigen::Vector3d& p_W) const {
    return (bounds_W.IsEmpty() || bounds_W.Contains(p_W)) &&
           (workspace_W.IsEmpty() || workspace_W.Contains(p_W));
  }
  bool Crops() const { return !bounds_W.IsEmpty() || !workspace_W.IsEmpty(); }
  /// Integrate the RGB images into per-vertex mesh colours (~1.3x slower).
  bool integrate_colour = false;
  /// OpenMP threads inside Open3D's integration (0 = Open3D's default: all cores).
  /// Open3D forks a parallel region per 16^3 voxel block; on this shared 2-core machine those
  /// fork/joins measured 10x slower under load than one thread (bench/fusion_bench.cc).
  int open3d_threads = 1;
  /// Fewer usable frames than this is an error (a single view is no reconstruction).
  int min_frames = 3;
};

/// A sparse TSDF volume (wrapper around Open3D's ScalableTSDFVolume).
class TsdfVolume {
 public:
  /// INVALID_ARGUMENT for a non-positive voxel size, truncation or depth limit.
  static absl::StatusOr<std::unique_ptr<TsdfVolume>> Create(const FusionOptions& options);
  ~TsdfVolume();
  TsdfVolume(const TsdfVolume&) = delete;
  TsdfVolume& operator=(const TsdfVolume&) = delete;

  /// Integrates one frame. `depth_mm` is CV_16UC1 (0 = invalid) of the camera's size; `rgb`
  /// (CV_8UC3 RGB) is needed only with integrate_colour. Returns the number of depth pixels
  /// integrated (after the depth limit and the bounds), or INVALID_ARGUMENT on a size/type
  /// mismatch or a non-finite pose.
  absl::StatusOr<int> Integrate(const cv::Mat& depth_mm, const cv::Mat& rgb,
                                const geometry::PinholeCamera& camera,
                                const geometry::RigidTransform& X_WC);

  /// Marching cubes over the volume. The mesh is in W, metres (colours if integrated).
  absl::StatusOr<scene::PlyData> ExtractMesh() const;

 private:
  struct Impl;
  explicit TsdfVolume(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

/// Statistics of FuseScene.
struct FusionSummary {
  int frames_total = 0;      ///< frames listed in pose_data.yaml
  int frames_used = 0;       ///< frames with images and some valid depth in bounds
  int64_t pixels_integrated = 0;
  double integrate_seconds = 0;
  double read_seconds = 0;
  double extract_seconds = 0;
};

/// Called after each frame with (frames done, frames total).
using FusionProgress = std::function<void(int done, int total)>;

/// Fuses every frame of `log` that has images. Errors (FAILED_PRECONDITION, naming the problem):
/// no frames; fewer than min_frames frames with images; no valid depth in bounds in any frame;
/// poses whose views never overlap (no 2 cm cell of the scene seen by two frames); an empty
/// mesh.
absl::StatusOr<scene::PlyData> FuseScene(const scene::SceneLog& log, const FusionOptions& options,
                                         FusionSummary* summary,
                                         const FusionProgress& progress = nullptr);

}  // namespace don::fusion
