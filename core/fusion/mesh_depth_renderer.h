#pragma once
// Depth (and the hit triangle) rendered from the reconstruction mesh, by ray casting with Embree.
//
// What it is for: "rendered depth" in the DON layout — globally consistent depth from the fused
// mesh rather than the noisy sensor — and, through the hit triangle's label, the object masks
// of change detection. Embree stays inside the .cc file.
//
// Frames and units: the mesh is in W, metres; the camera pose is X_WC (OpenCV camera frame, see
// geometry/camera.h). Each pixel casts one ray through its centre with direction (x, y, 1) in C,
// so the hit distance along that ray is the z-depth directly (not the ray length). Rays start at
// the camera centre; back faces count as hits (a TSDF mesh is not always closed).
//
// Thread safety: immutable after Create(); Render() may be called from several threads, and
// each call itself uses Options::num_threads threads (Embree's packet calls, 4x4 pixel packets).

#include <memory>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/geometry/camera.h"
#include "core/geometry/rigid_transform.h"
#include "opencv2/core.hpp"

namespace don::fusion {

class MeshDepthRenderer {
 public:
  struct Options {
    int num_threads = 2;
  };

  /// INVALID_ARGUMENT for no triangles, non-finite vertices or indices out of range; INTERNAL if
  /// Embree fails.
  static absl::StatusOr<std::unique_ptr<MeshDepthRenderer>> Create(
      const std::vector<Eigen::Vector3f>& vertices_W,
      const std::vector<Eigen::Vector3i>& triangles, const Options& options);
  ~MeshDepthRenderer();
  MeshDepthRenderer(const MeshDepthRenderer&) = delete;
  MeshDepthRenderer& operator=(const MeshDepthRenderer&) = delete;

  /// Renders z-depth in metres (CV_32FC1, 0 where no hit) and, when `triangle_id` is not null,
  /// the index of the hit triangle (CV_32SC1, -1 where no hit). Reuses the output images when
  /// they already have the camera's size and type.
  absl::Status Render(const geometry::PinholeCamera& camera, const geometry::RigidTransform& X_WC,
                      cv::Mat* depth_m, cv::Mat* triangle_id) const;

  int64_t num_triangles() const;

 private:
  struct Impl;
  explicit MeshDepthRenderer(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace don::fusion
