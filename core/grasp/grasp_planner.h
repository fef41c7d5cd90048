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
//  1a. Smoothing (smooth_radius_m > 0): the points near the target are moved onto the local
//     quadratic surface of their neighbours (PCL MovingLeastSquares, order 2) before anything
//     else uses them, the collision checks included. The fused cloud of a few views is a
//     surface 2-4 mm thick (the sensor's axial noise, about 1.3 mm per view at 0.5 m, and 4 mm
//     voxels); its outermost points block closing fingers that have room (most poses within
//     5 mm of a shoe's collar were rejected for points in the closing sweep or the fingers), and
//     decide where step 4d's pads touch first. The few points the fit drops (too few
//     neighbours: isolated noise) are no obstacles either. Measured in docs/results.md,
//     "Scenarios ii and iii" (the defaults' table).
//  2. Seeds: up to max_samples cloud points within sample_radius_m of the target, drawn with
//     weight 1 / max(r, 5 mm) at distance r when there are more (about as many per mm of radius
//     near the target as far from it; uniform draws from a surface favour the rim). For seed q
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
//     Their contacts' normals, and their pads' in step 4d, are estimated over
//     line_normal_radius_m (6 mm), not normal_radius_m (12 mm): the wider normals blend the top
//     face into the first millimetres of the side faces, where these contacts lie.
//  2c. Wall pinches (wall_thickness_m > 0): every point seed also makes the pinch of a thin wall
//     of wall_thickness_m through it, the second contact q + w s n on the side s of the normal
//     line with more cloud points within a few mm (the wall's other face, when a view saw it;
//     their mean normal is then the far contact's normal, else it is taken parallel).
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
//     meet the pads rather than the fingertips' edges; when nothing is feasible, the next
//     (shallower) depth.
//  4. Pruning: width > opening - 2 contact_margin_m; antipodal angle
//     max(angle(n_q, y), angle(n_q', y)) (normals unsigned) > max_antipodal_deg; any swept box
//     below table + table_clearance_m; any cloud point in a swept box (inflated by
//     collision_margin_m) or in the closing sweep outside the contacts (+ contact_margin_m).
//  4b. Pad support: cloud points of the seed contact's face (within contact_margin_m of it
//     along y, within the finger's width along x) inside the pad (pad_length_m from the tips)
//     must span at least min_pad_support_m along z. A contact on a rim's last millimetres,
//     where the pad would meet the edge with its tip row only, is dropped.
//  4c. Free space (when given the depth images): a cloud is only what the views saw, and
//     space no view saw into (under a shoe's tongue, behind a wall seen from one side) is not
//     known to be free. Points every free_space_step_m over the fingers' final volumes and their
//     closing paths count as seen free when some view's depth ray passed them (the view's depth
//     at their projection is beyond them by free_space_margin_m); a pose where more than
//     max_unobserved_fraction of them are unseen is dropped.
//  4d. Pad contacts (max_pad_normal_deg < 90): each finger's pad closes on the
//     cloud as the simulated pad does. Rays every pad_ray_spacing_m over the pad
//     (finger_width_m across, pad_length_m from the tip) move along the closing axis; a ray
//     touches the first cloud point within pad_ray_radius_m of it; the patch is every ray within
//     pad_compliance_m of the pad's first touch. The patch's mean normal (turned to face the
//     pad) is the direction of the pad's contact force; a pose where it is more than
//     max_pad_normal_deg off the closing axis for either pad would slip, and one where a pad
//     touches nothing would close on nothing. The normals at two points (step 4) miss a pad
//     that meets a curved rim or a sloping face beside the contact.
//  5. Cost (lower is better): d / target_distance_scale_m + antipodal / antipodal_scale_deg
//     + approach_weight * (angle from vertical / 90 degrees) (+ wall_pinch_cost for a wall
//     pinch), where d is the distance from the target to the contact segment [q, q']. It is
//     known before step 4: pairs go nearest the target first, and a pair or pose whose cost
//     cannot beat the 20 best feasible so far is not checked (the result is the same).
// Limits: normals are unoriented, so a "grasp" across a gap between two objects whose facing
// walls are parallel is possible when the closing sweep sees nothing else; the arm behind the
// palm is not modelled.
// Thread-safe: a pure function.

#include <cstdint>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "core/geometry/camera.h"
#include "core/geometry/rigid_transform.h"
#include "core/robot/robot.h"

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
  double pad_length_m = 0.02;        ///< the fingers' contact pads, from the tips along -z_G
};

struct GraspPlannerOptions {
  GripperGeometry gripper;
  double table_height_m = 0.0;
  double table_crop_m = 0.008;       ///< cloud points below table + this are the table
  double table_clearance_m = 0.004;  ///< the gripper stays this far above the table
  double sample_radius_m = 0.035;
  /// Seeds (step 2), drawn nearer the target more densely when there are more points.
  int max_samples = 400;
  int approach_samples = 16;
  double max_approach_from_vertical_deg = 90.0;
  double normal_radius_m = 0.012;
  /// Step 2b's normals: the target lines' contacts and their pads' patches (step 4d) use
  /// normals estimated over this radius (<= 0 or equal to normal_radius_m: the same normals).
  double line_normal_radius_m = 0.006;
  /// Step 1a: moving-least-squares smoothing radius of the points near the target (0: off).
  /// 6 mm: on the shoe scenarios 5, 8 and 12 mm did worse (git show 9a455f9:docs/results.md,
  /// "Scenarios ii and iii, eighth attempt").
  double smooth_radius_m = 0.006;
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
  /// How far the fingertips (G's origin) go beyond the contacts along z_G, tried in order; the
  /// next is tried only when no candidate is feasible at the one before. 5 mm: the contacts on
  /// the pads' outer quarter (the simulated pads are 20 mm long from the tip). Measured on the
  /// shoe scenarios, 5 mm did better than 2.5 mm (docs/results.md, "Scenarios ii and iii", the
  /// defaults' table) and than the pads' centre (10 mm) and 0 mm (git show
  /// 9a455f9:docs/results.md, "Scenarios ii and iii, fourth attempt"): deeper fingertips meet
  /// more of the part's surroundings.
  std::vector<double> contact_depths_m = {0.005, 0.0};
  /// Pad support (step 4b): the seen face at the seed contact must span at least this along
  /// the approach axis inside the pad; 0 turns the check off.
  double min_pad_support_m = 0.005;
  /// Free space (step 4c, when PlanGrasp is given the views): at most this fraction of the
  /// samples of the fingers' final volumes and closing paths may be unobserved (no view saw
  /// past them); 1 turns the check off.
  double max_unobserved_fraction = 0.2;
  double free_space_margin_m = 0.003;  ///< seen free: at least this in front of the depth
  double free_space_step_m = 0.005;    ///< sample spacing in the fingers' volumes
  /// Pad contacts (step 4d): the most either pad's predicted contact force may lean off the
  /// closing axis; >= 90 turns the check off. 30 is the simulated friction cone (34 degrees)
  /// less the cloud's normal noise. On the raw cloud it changed single trials both ways and no
  /// total; on the smoothed cloud (step 1a) it adds to it (git show 9a455f9:docs/results.md,
  /// "Scenarios ii and iii, fifth attempt" and "eighth attempt").
  double max_pad_normal_deg = 30.0;
  double pad_ray_spacing_m = 0.005;  ///< the pad's rays (the simulated pad's spacing)
  double pad_ray_radius_m = 0.0025;  ///< cloud points this near a ray stop it
  /// Rays within this of the pad's first touch are in the patch: the pad's give (the simulated
  /// pad's is 1.5 mm). 3 mm, which also covered the raw cloud's noise, let a pad whose corner
  /// alone touches a sloping rim pass.
  double pad_compliance_m = 0.0015;
  double target_distance_scale_m = 0.01;
  double antipodal_scale_deg = 10.0;
  double approach_weight = 0.5;
  uint32_t seed = 1;  ///< seed subsampling when more than max_samples seeds
  /// Threads for step 1a's smoothing and the normals (1-64); the plan does not depend on it.
  int threads = 2;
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
  /// Step 4d: the larger angle of the two pads' predicted contact forces off the closing axis
  /// (0 when the check is off).
  double pad_normal_deg = 0;
  int pad_rays = 0;  ///< step 4d: the rays in the smaller of the two predicted patches
  double cost = 0;
};

/// A gripper pose that step 4 dropped (GraspPlan::nearest_rejected): why no grasp nearer the
/// target was taken.
struct RejectedPose {
  /// "table", "cloud: finger", "cloud: palm", "cloud: closing sweep", "unsupported",
  /// "unobserved" or "pad slip".
  std::string reason;
  double cost = 0;
  double target_distance_m = 0;
  double width_m = 0;
  double contact_depth_m = 0;
  double approach_from_vertical_deg = 0;
  bool wall_pinch = false;
  /// For "cloud: ...": the first cloud point found in the gripper, in G (fingertips' frame).
  Eigen::Vector3d blocking_point_G = Eigen::Vector3d::Zero();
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
  int unsupported = 0;  ///< poses whose pad would hold too little of the part (step 4b)
  int unobserved = 0;   ///< poses whose fingers would go where no view saw (step 4c)
  /// Poses whose pads would close on nothing or slip (step 4d).
  int pad_slips = 0;
  int contact_depths_tried = 0;  ///< how many of contact_depths_m were tried
  /// Pairs and poses not checked for collision: their (lowest possible) cost was no better
  /// than 20 feasible candidates' already found. Pairs are tried nearest the target first.
  int bounded = 0;
  /// The dropped poses of lowest cost (at most 8, lowest first), for diagnosis.
  std::vector<RejectedPose> nearest_rejected;
};

/// The depth images the cloud came from, for the free-space check (step 4c).
struct DepthViews {
  geometry::PinholeCamera camera = geometry::PinholeCamera::Carmine();
  std::vector<robot::RgbdFrame> frames;  ///< depth_mm (CV_16UC1, camera's size) and X_WC used
};

/// Plans a grasp of the target. `views` (optional): the depth images behind the cloud, so that
/// the fingers go only where a view saw free space. INVALID_ARGUMENT: non-finite target, bad
/// options, or a view's depth image not CV_16UC1 of the camera's size. NOT_FOUND: no cloud
/// points near the target, or no feasible grasp (the message counts the reasons).
absl::StatusOr<GraspPlan> PlanGrasp(const std::vector<Eigen::Vector3f>& cloud_W,
                                    const Eigen::Vector3d& target_W,
                                    const GraspPlannerOptions& options = {},
                                    const DepthViews* views = nullptr);

/// How far from the target PlanGrasp uses cloud points: points farther away, or lower than
/// table_height_m + table_crop_m (the table), cannot change its plan. For cropping the cloud
/// before planning (GraspPipeline does).
double PlannerCloudRadius(const GraspPlannerOptions& options);

/// Step 1a on its own: each point moved onto the quadratic surface fitted (moving least squares)
/// to its neighbours within radius_m. Points with too few neighbours may be dropped; non-finite
/// points are. The result does not depend on `threads`. INVALID_ARGUMENT: radius_m outside
/// (0, 0.05], threads outside [1, 64].
absl::StatusOr<std::vector<Eigen::Vector3f>> SmoothPoints(
    const std::vector<Eigen::Vector3f>& points_W, double radius_m, int threads = 1);

/// Whether point p_W lies in the gripper's volume (fingers and palm, inflated by margin_m) at
/// pose X_WG with the fingers opening_m apart (<= 0: fully open), without the approach sweep.
/// For tests and visualisation.
bool GripperContains(const geometry::RigidTransform& X_WG, const GripperGeometry& gripper,
                     const Eigen::Vector3d& p_W, double margin_m = 0.0, double opening_m = 0.0);

}  // namespace don::grasp
