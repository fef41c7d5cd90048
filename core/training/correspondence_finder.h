#pragma once
// Pixel correspondences between two frames of a scene, found by reprojection through depth
// rendered from the reconstruction and the camera poses (paper §3.1; never from simulator
// ground truth).
//
// For a pixel u_a of frame A with rendered depth z_a > 0:
//   p_Ca = z_a * Ray_a(u_a),   p_Cb = X_CbW * X_WCa * p_Ca,   u_b = Project_b(p_Cb)
// u_b is kept when it lies inside B's image, p_Cb.z > 0, and B sees that surface: B's rendered
// depth at round(u_b) is valid and >= p_Cb.z - occlusion_tolerance (3 mm in the paper; a
// smaller B depth means something in front of the point occludes it) and also not much
// farther (<= p_Cb.z + max_depth_gap, rejecting depth edges where rounding jumps surfaces).
//
// Pixels are (u, v) integers; `FlatIndex` = v * width + u, the layout descriptor tensors use.

#include <cstdint>
#include <random>
#include <vector>

#include "absl/status/statusor.h"
#include "core/geometry/camera.h"
#include "core/geometry/rigid_transform.h"
#include "opencv2/core.hpp"

namespace don::training {

/// What the finder needs of one frame (images are borrowed, not copied).
struct FrameGeometry {
  geometry::PinholeCamera camera = geometry::PinholeCamera::Carmine();
  geometry::RigidTransform X_WC = geometry::RigidTransform::Identity();
  cv::Mat depth_mm;  ///< CV_16UC1 depth rendered from the reconstruction, 0 = none
  cv::Mat mask;      ///< CV_8UC1 object mask (nonzero = object), or empty for "everywhere"
};

struct CorrespondenceOptions {
  int max_samples = 10000;             ///< pixels sampled on A's mask
  double occlusion_tolerance_m = 0.003;
  double max_depth_gap_m = 0.01;
  bool sample_on_mask = true;          ///< false: sample anywhere with valid depth
};

/// Matched pixel pairs; entries with the same position correspond.
struct Correspondences {
  std::vector<int32_t> flat_a;  ///< v_a * width_a + u_a
  std::vector<int32_t> flat_b;  ///< v_b * width_b + u_b
  size_t size() const { return flat_a.size(); }
};

/// Finds up to `max_samples` correspondences from A to B (sampling without replacement among
/// A's valid pixels). INVALID_ARGUMENT if image types or sizes disagree with the cameras.
absl::StatusOr<Correspondences> FindCorrespondences(const FrameGeometry& a,
                                                    const FrameGeometry& b,
                                                    const CorrespondenceOptions& options,
                                                    std::mt19937* rng);

/// Checks a frame's images against its camera (used by the finder and the dataset loader).
absl::Status ValidateFrameGeometry(const FrameGeometry& frame, const char* name);

}  // namespace don::training
