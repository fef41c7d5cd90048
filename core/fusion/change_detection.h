#pragma once
// Change detection on the reconstruction: the table plane, the objects on it, and a label per
// mesh vertex and triangle (paper §3.2 / appendix B: "crop the reconstruction above the table
// and render it into each frame").
//
// Method: (1) RANSAC (PCL, SACMODEL_PERPENDICULAR_PLANE) for a plane within `max_tilt_rad` of
// horizontal (W's +z), fitted to a subsample of the mesh vertices; the table is the plane with
// the most inliers, and it must cover at least `min_table_extent_m` in both horizontal axes.
// (2) Keep vertices whose signed height above the plane is in (min_height_m, max_height_m) and
// whose (x, y) lies in the workspace square. (3) Euclidean clustering (PCL) of those points with
// `cluster_tolerance_m`; clusters with fewer than `min_cluster_vertices` are dropped as noise.
// (4) Vertices just above the table (height > grow_min_height_m) within `cluster_tolerance_m`
// of a cluster join it, so masks reach down to the contact with the table. A triangle takes the
// label of any labelled vertex.
//
// Frames and units: W, metres; the plane is n_W . p_W + d = 0 with n_W pointing up (n_z > 0).
// Object ids are 1..N ordered by decreasing vertex count (deterministic). PCL stays in the .cc.
// Thread safety: a pure function.

#include <vector>

#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "core/scene/ply_io.h"

namespace don::fusion {

struct ChangeDetectionOptions {
  Eigen::Vector3d workspace_centre_W = Eigen::Vector3d(0.6, 0.0, 0.0);
  double workspace_half_size_m = 0.3;  ///< square in x, y around the centre
  double max_tilt_rad = 0.26;          ///< table normal within 15 degrees of +z
  double plane_distance_m = 0.004;     ///< RANSAC inlier distance
  double min_table_extent_m = 0.15;    ///< the inliers' x and y ranges must reach this
  double min_height_m = 0.005;         ///< seed points: this far above the table ...
  double max_height_m = 0.45;          ///< ... and at most this high
  double grow_min_height_m = 0.002;    ///< growth toward the table stops here
  double cluster_tolerance_m = 0.01;
  int min_cluster_vertices = 300;
  int ransac_max_points = 60000;  ///< vertex subsample for RANSAC
  int ransac_iterations = 300;
  unsigned seed = 1;
};

struct DetectedObject {
  int id = 0;                 ///< 1..N
  int num_vertices = 0;
  Eigen::Vector3d centroid_W = Eigen::Vector3d::Zero();
  Eigen::Vector3d min_W = Eigen::Vector3d::Zero(), max_W = Eigen::Vector3d::Zero();
  double height_m = 0;        ///< highest vertex above the table
};

struct ChangeDetectionResult {
  Eigen::Vector3d table_normal_W = Eigen::Vector3d::UnitZ();
  double table_offset = 0;          ///< d in n . p + d = 0
  int table_inliers = 0;
  double table_rms_m = 0;           ///< RMS distance of the inliers to the plane
  std::vector<DetectedObject> objects;
  std::vector<int> vertex_label;    ///< 0 = table / background, k = object k
  std::vector<int> triangle_label;  ///< as vertex_label, one per triangle
};

/// FAILED_PRECONDITION (naming the problem) when the mesh has no vertices, no horizontal plane
/// large enough to be the table is found ("no table in view"), or nothing above the table in the
/// workspace survives clustering ("no object found").
absl::StatusOr<ChangeDetectionResult> DetectObjects(const scene::PlyData& mesh,
                                                    const ChangeDetectionOptions& options);

}  // namespace don::fusion
