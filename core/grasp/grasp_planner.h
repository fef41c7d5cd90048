#pragma once
// Antipodal parallel-jaw grasp planning around a target point on a fused point cloud.
//
// What it is for: given the scene's point cloud and the 3D point the user wants grasped, find a
// gripper pose that closes the fingers across the object at (or right next to) that point, with
// the fingers and palm clear of the rest of the scene and of the table.
//
// Frames and units (core/robot/robot.h): W world, z up, the table top is the plane
// z = table_height_m. G the gripper: origin between the fingertips, z_G the approach direction,
// y_G the closing direction, x_G = y_G x z_G. Metres and degrees as named.
//
// Gripper model in G (a box per part; the open fingers' inner faces at y = +-h, h = opening/2,
// the opening being the candidate's pre-shape, see pre_grasp_clearance_m):
//   fingers  |x| <= finger_width/2, h <= |y| <= h + finger_thickness, -finger_length <= z <= 0
//   palm     |x| <= palm_width/2,  |y| <= h + finger_thickness,
//            -finger_length - palm_depth <= z <= -finger_length
// The approach moves G from the pre-grasp pose (approach_distance_m back along z_G) to X_WG,
// so fingers and palm sweep their boxes extended by that distance toward -z. Closing sweeps the
// fingers' width between y = +-h and the contacts.
//
// Method (after antipodal samplers such as GPD / Dex-Net, simplified):
//  1. The cloud minus the table (points below table + table_crop_m); normals by PCL
//     (NormalEstimation, radius normal_radius_m, unoriented).
//  2. Seeds: up to max_samples cloud points within sample_radius_m of the target. For seed q
//     with normal n, the opposite contact q' is the nearest point within line_radius_m of the
//     line q + t n (|t| >= min_width_m) whose normal is within max_antipodal_deg of n. The
//     closing axis y is the mean of the two normals (each turned to point from q to q'), the
//     centre c = (q + q') / 2, the width (q' - q) . y.
//  2b. Target-line seeds: for lines through target - s * n_t (s in axis_depths_m, n_t the
//     target's normal turned outward) along axis_directions directions y perpendicular to n_t, the
//     outermost cloud points within line_radius_m of the line on either side are a contact pair
//     (closing fingers touch the outermost surface first); pairs then go through 2-5 like seeds.
//     They give pinches whose segment passes right under a target on a top face, where point
//     seeds rarely find a partner.
//  2c. Wall pinches (wall_thickness_m > 0): every point seed also makes the pinch of a thin wall
//     of wall_thickness_m through it, the second contact q + w s n on the side s of the normal
//     line with more cloud points within a few mm (the wall's other face, when a view saw it).
//     A shoe's collar, a cup's rim or a box's flap is a wall whose far face is often hidden or
//     closer than min_width_m, so its seeds find no partner. The fingers then straddle the wall
//     with one of them in the space behind it; steps 3-4 keep the pinch only when that space is
//     free in the cloud (behind the side of a solid there are its other faces, or the table), and
//     the cost adds wall_pinch_cost, since the far face's angle is not measured. A measured
//     pair narrower than min_width_m, or whose segment q -> q' is more than max_antipodal_deg
//     off the closing axis (two points side by side on one face, from a target line along a
//     wall), is a wall pinch too: the fingers straddle the face at the pair's midpoint, and the
//     contacts (and the target distance) are taken there. With wall pinches off, such pairs are
//     dropped as not antipodal.
//  3. Approaches: approach_samples directions z perpendicular to y, keeping those within
//     max_approach_from_vertical_deg of straight down (-z_W); x = y x z.
//     G's origin is the contacts' midpoint c moved contact_depths_m[0] along z, so the contacts
//     meet the pads' centres rather than the fingertips' edges; when nothing is feasible, the
//     next (shallower) depth.
//  4. Pruning: width > opening - 2 contact_margin_m; antipodal angle
//     max(angle(n_q, y), angle(n_q', y)) (normals unsigned) > max_antipodal_deg; any swept box
//     below table + table_clearance_m; any cloud point in a swept box (inflated by
//     collision_margin_m) or in the closing sweep outside the contacts (+ contact_margin_m).
//  5. Cost (lower is better): d / target_distance_scale_m + antipodal / antipodal_scale_deg
//     + approach_weight * (angle from vertical / 90 degrees) (+ wall_pinch_cost for a wall
//     pinch), where d is the distance from the target to the contact segment [q, q'].
// Limits: normals are unoriented, so a "grasp" across a gap between two objects whose facing
// walls are parallel is possible when the closing sweep sees nothing else; the arm behind the
// palm is not modelled.
// Thread-safe: a pure function.

#include <cstdint>
#include <vector>

#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "core/geometry/rigid_transform.h"

namespace don::grasp {

/// The parallel-jaw gripper's geometry (defaults: the simulated gripper, 85 mm opening and 45
/// mm fingers; the widths and palm are assumptions of this planner).
struct GripperGeometry {
  double max_opening_m = 0.085;
  double finger_length_m = 0.045;
  double finger_width_m = 0.02;      ///< along x_G
  double finger_thickness_m = 0.01;  ///< along y_G
  double palm_width_m = 0.04;        ///< along x_G
  double palm_depth_m = 0.03;        ///< along z_G
};

struct GraspPlannerOptions {
  GripperGeometry gripper;
  double table_height_m = 0.0;
  double table_crop_m = 0.008;       ///< cloud points below table + this are the table
  double table_clearance_m = 0.004;  ///< the gripper stays this far above the table
  double sample_radius_m = 0.035;
  int max_samples = 96;
  int approach_samples = 16;
  double max_approach_from_vertical_deg = 90.0;
  double normal_radius_m = 0.012;
  double line_radius_m = 0.004;
  double min_width_m = 0.006;
  double contact_margin_m = 0.004;
  double collision_margin_m = 0.003;
  double max_antipodal_deg = 20.0;
  /// Target-line seeds (step 2b): axis_directions closing directions over half a turn, on lines
  /// axis_depths_m under the target. 0 or empty: point seeds only.
  int axis_directions = 12;
  std::vector<double> axis_depths_m = {0.004, 0.008, 0.012};
  /// Wall pinches (step 2c): the assumed wall thickness; 0 turns them off. Behind the seed, cloud
  /// points up to wall_thickness_m + contact_margin_m away count as the wall's far face.
  double wall_thickness_m = 0.004;
  double wall_pinch_cost = 0.5;  ///< added to a wall pinch's cost (>= 0)
  double approach_distance_m = 0.10;  ///< pre-grasp back-off along -z_G
  /// The pre-shape: the fingers open to the pair's width plus this on each side (at most the
  /// gripper's stroke) before the approach, so that around a thin part (a wall, a flap) they
  /// need only that much free space. <= 0: always fully open.
  double pre_grasp_clearance_m = 0.015;
  /// How far the fingertips (G's origin) go beyond the contacts along z_G, tried in order: the
  /// first puts the contacts at the finger pads' centres (the simulated pads are 20 mm long
  /// from the tip); the next is tried only when no candidate is feasible at the one before.
  std::vector<double> contact_depths_m = {0.01, 0.0};
  double target_distance_scale_m = 0.01;
  double antipodal_scale_deg = 10.0;
  double approach_weight = 0.5;
  uint32_t seed = 1;  ///< seed subsampling when more than max_samples seeds
};

struct GraspCandidate {
  geometry::RigidTransform X_WG = geometry::RigidTransform::Identity();
  Eigen::Vector3d contact_a_W = Eigen::Vector3d::Zero();  ///< the seed contact q
  Eigen::Vector3d contact_b_W = Eigen::Vector3d::Zero();  ///< the opposite contact q'
  double width_m = 0;
  double opening_m = 0;  ///< the pre-shape: the finger opening before the approach
  double antipodal_deg = 0;
  double target_distance_m = 0;  ///< from the target to the contact segment
  double approach_from_vertical_deg = 0;
  /// A wall pinch (step 2c): the far contact is not measured. For a seed's pinch contact_b_W is
  /// assumed wall_thickness_m behind the seed; for a side-by-side pair both contacts are at the
  /// pair's midpoint, width_m apart along the closing axis.
  bool wall_pinch = false;
  double cost = 0;
};

struct GraspPlan {
  GraspCandidate best;
  geometry::RigidTransform X_WG = geometry::RigidTransform::Identity();  ///< = best.X_WG
  /// X_WG moved approach_distance_m back along its z axis.
  geometry::RigidTransform X_WG_pregrasp = geometry::RigidTransform::Identity();
  double approach_distance_m = 0;
  /// Feasible candidates, best first (at most 20).
  std::vector<GraspCandidate> feasible;
  // Bookkeeping: seeds tried, and why candidates fell out.
  int seeds = 0;
  int no_opposite_contact = 0;  ///< seeds without an antipodal partner on their normal line
  int wall_pinches = 0;         ///< wall-pinch contact pairs tried (step 2c)
  int too_wide = 0;
  int not_antipodal = 0;
  /// (seed, approach, contact depth) poses checked for collision: each contact depth tried
  /// (see contact_depths_m) checks its own poses, and these counts add them up.
  int candidates = 0;
  int table_collisions = 0;
  int cloud_collisions = 0;
  int contact_depths_tried = 0;  ///< how many of contact_depths_m were tried
};

/// Plans a grasp of the target. INVALID_ARGUMENT: non-finite target or bad options.
/// NOT_FOUND: no cloud points near the target, or no feasible grasp (the message counts the
/// reasons).
absl::StatusOr<GraspPlan> PlanGrasp(const std::vector<Eigen::Vector3f>& cloud_W,
                                    const Eigen::Vector3d& target_W,
                                    const GraspPlannerOptions& options = {});

/// Whether point p_W lies in the gripper's volume (fingers and palm, inflated by margin_m) at
/// pose X_WG with the fingers opening_m apart (<= 0: fully open), without the approach sweep.
/// For tests and visualisation.
bool GripperContains(const geometry::RigidTransform& X_WG, const GripperGeometry& gripper,
                     const Eigen::Vector3d& p_W, double margin_m = 0.0, double opening_m = 0.0);

}  // namespace don::grasp
