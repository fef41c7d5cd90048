#pragma once
// Change detection on the reconstruction: the table plane, the objects on it, and a label per
// mesh vertex and triangle (paper §3.2 / appendix B: "crop the reconstruction above the table
// and render it into each frame").
//
// Method: (1) The table: with `up_W` given, RANSAC (PCL, SACMODEL_PERPENDICULAR_PLANE) for a
// plane within `max_tilt_rad` of it; without (the default: W may be any frame a lab chose, see
// workspace.h), RANSAC for the largest plane of any orientation, oriented so that the cameras
// look down on it, and accepted only when at most `max_below_fraction` of the reconstruction
// lies more than `below_tolerance_m` below it (a box's top has the table below it; the table
// has nothing below it); up to `max_plane_candidates` planes are tried, largest first. The table
// must cover at least `min_table_extent_m` along both in-plane principal axes. (2) Keep vertices
// whose signed height above the plane is in (min_height_m, max_height_m) and that lie within
// `workspace_radius_m` of the workspace centre, measured along the table. (3) Euclidean
// clustering (PCL) of those points with `cluster_tolerance_m`; clusters with fewer than
// `min_cluster_vertices` are dropped as noise. (4) Vertices just above the table (height >
// grow_min_height_m) within `cluster_tolerance_m` of a cluster join it, so masks reach down to
// the contact with the table. A triangle takes the label of any labelled vertex.
//
// Frames and units: W, metres; the plane is n_W . p_W + d = 0 with n_W pointing up (toward the
// cameras).
// Object ids are 1..N ordered by decreasing vertex count (deterministic). PCL stays in the .cc.
// Thread safety: a pure function.

#include <optional>
#include <vector>

#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "core/scene/ply_io.h"

namespace don::fusion {

struct ChangeDetectionOptions {
  /// Objects are searched within workspace_radius_m of this point, measured along the table
  /// (ProcessScene passes the scan's gaze point or the user's override; see workspace.h).
  Eigen::Vector3d workspace_centre_W = Eigen::Vector3d::Zero();
  double workspace_radius_m = 0.55;
  /// Known up direction (unit): then the table is the plane within max_tilt_rad of it.
  std::optional<Eigen::Vector3d> up_W;
  double max_tilt_rad = 0.26;          ///< with up_W: table normal within 15 degrees of it
  /// The scan's camera centres: the table's up side is the side they are on (without them, the
  /// side most of the reconstruction is on).
  std::vector<Eigen::Vector3d> camera_positions_W;
  double below_tolerance_m = 0.03;     ///< without up_W: "below the table" starts here ...
  double max_below_fraction = 0.2;     ///< ... and at most this fraction of vertices may be there
  int max_plane_candidates = 3;        ///< without up_W: planes tried, largest first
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

/// FAILED_PRECONDITION (naming the problem, what was searched and how to override it) when the
/// mesh has no vertices, no plane that can be the table is found ("no table in view"), or
/// nothing above the table in the workspace survives clustering ("no object found").
absl::StatusOr<ChangeDetectionResult> DetectObjects(const scene::PlyData& mesh,
                                                    const ChangeDetectionOptions& options);

}  // namespace don::fusion
