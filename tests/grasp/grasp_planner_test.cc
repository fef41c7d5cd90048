#include "core/grasp/grasp_planner.h"

#include <algorithm>
#include <limits>
#include <random>

#include "core/grasp/point_cloud.h"
#include "gtest/gtest.h"

namespace don::grasp {
namespace {

using geometry::RigidTransform;

constexpr double kSpacing = 0.003;  // synthetic sampling, about a fused cloud's voxel size

// Synthetic scenes: the table top (z = 0) around the workspace centre plus objects' visible
// surfaces, with 0.5 mm Gaussian noise (seeded) unless told otherwise.
class Scene {
 public:
  explicit Scene(uint32_t seed = 3, double noise_m = 0.0005) : rng_(seed), noise_(0.0, noise_m) {
    for (double x = 0.45; x <= 0.75; x += 0.004) {
      for (double y = -0.15; y <= 0.15; y += 0.004) Add({x, y, 0});
    }
  }
  // Vertical cylinder standing on the table: side and top cap.
  void AddCylinder(const Eigen::Vector2d& centre, double radius, double height) {
    const int sides = static_cast<int>(2 * M_PI * radius / kSpacing);
    for (double z = kSpacing; z <= height; z += kSpacing) {
      for (int s = 0; s < sides; ++s) {
        const double a = 2 * M_PI * s / sides;
        Add({centre.x() + radius * std::cos(a), centre.y() + radius * std::sin(a), z});
      }
    }
    for (double x = -radius; x <= radius; x += kSpacing) {
      for (double y = -radius; y <= radius; y += kSpacing) {
        if (x * x + y * y < radius * radius) Add({centre.x() + x, centre.y() + y, height});
      }
    }
  }
  // Axis-aligned box on the table: four sides and the top.
  void AddBox(const Eigen::Vector2d& centre, const Eigen::Vector3d& size) {
    const Eigen::Vector3d lo(centre.x() - size.x() / 2, centre.y() - size.y() / 2, 0);
    const Eigen::Vector3d hi(centre.x() + size.x() / 2, centre.y() + size.y() / 2, size.z());
    for (double a = lo.x(); a <= hi.x() + 1e-9; a += kSpacing) {
      for (double b = lo.y(); b <= hi.y() + 1e-9; b += kSpacing) Add({a, b, hi.z()});
      for (double z = kSpacing; z <= hi.z(); z += kSpacing) {
        Add({a, lo.y(), z});
        Add({a, hi.y(), z});
      }
    }
    for (double b = lo.y(); b <= hi.y() + 1e-9; b += kSpacing) {
      for (double z = kSpacing; z <= hi.z(); z += kSpacing) {
        Add({lo.x(), b, z});
        Add({hi.x(), b, z});
      }
    }
  }
  // A vertical wall in the plane x = x0 standing on the table, its face toward -x sampled (the
  // far face unseen, as a shoe's collar seen from outside), plus its top edge.
  void AddWallFace(double x0, double half_length, double height) {
    for (double y = -half_length; y <= half_length + 1e-9; y += kSpacing) {
      for (double z = kSpacing; z <= height; z += kSpacing) Add({x0, y, z});
    }
  }
  // A ramp on the face y = y0 of a box (x0 <= x <= x1): from z_lo to z_hi the surface leans out
  // to y0 + protrusion at z_hi, then steps back to the face.
  void AddRamp(double x0, double x1, double y0, double z_lo, double z_hi, double protrusion) {
    for (double x = x0; x <= x1 + 1e-9; x += kSpacing) {
      for (double z = z_lo; z <= z_hi + 1e-9; z += kSpacing / 2) {
        Add({x, y0 + protrusion * (z - z_lo) / (z_hi - z_lo), z});
      }
      for (double dy = 0; dy < protrusion; dy += kSpacing / 2) Add({x, y0 + dy, z_hi});
    }
  }
  const std::vector<Eigen::Vector3f>& cloud() const { return cloud_; }

 private:
  void Add(const Eigen::Vector3d& p) {
    cloud_.emplace_back(
        (p + Eigen::Vector3d(noise_(rng_), noise_(rng_), noise_(rng_))).cast<float>());
  }
  std::mt19937 rng_;
  std::normal_distribution<double> noise_;
  std::vector<Eigen::Vector3f> cloud_;
};

double AngleDeg(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return std::acos(std::clamp(std::abs(a.normalized().dot(b.normalized())), 0.0, 1.0)) * 180 / M_PI;
}

// Independent collision check at the final pose: no cloud point inside the fingers or palm, and
// the gripper's lowest corner above the table.
void ExpectCollisionFree(const GraspPlan& plan, const std::vector<Eigen::Vector3f>& cloud,
                         const GripperGeometry& gripper) {
  int inside = 0;
  for (const Eigen::Vector3f& p : cloud) {
    if (GripperContains(plan.X_WG, gripper, p.cast<double>(), 0.0, plan.best.opening_m)) ++inside;
  }
  EXPECT_EQ(inside, 0);
  const double h = gripper.max_opening_m / 2 + gripper.finger_thickness_m;
  double lowest = 1e9;
  for (const RigidTransform& X_WG : {plan.X_WG, plan.X_WG_pregrasp}) {
    for (double x : {-gripper.palm_width_m / 2, gripper.palm_width_m / 2}) {
      for (double y : {-h, h}) {
        for (double z : {0.0, -gripper.finger_length_m - gripper.palm_depth_m}) {
          lowest = std::min(lowest, (X_WG * Eigen::Vector3d(x, y, z)).z());
        }
      }
    }
  }
  EXPECT_GT(lowest, 0.0);
}

TEST(GraspPlannerTest, GraspsACylinderAcrossItsAxisAtTheTarget) {
  Scene scene;
  scene.AddCylinder({0.6, 0.0}, 0.025, 0.08);
  const Eigen::Vector3d target_W(0.6 - 0.025, 0.0, 0.05);  // on the side, facing -x
  GraspPlannerOptions options;
  auto plan = PlanGrasp(scene.cloud(), target_W, options);
  ASSERT_TRUE(plan.ok()) << plan.status();
  const Eigen::Vector3d y_G = plan->X_WG.linear().col(1);
  const Eigen::Vector3d z_G = plan->X_WG.linear().col(2);
  // The closing axis is horizontal and radial (antipodal on a cylinder), the contacts straddle
  // the target, the fingers reach around it.
  EXPECT_LT(AngleDeg(y_G, Eigen::Vector3d::UnitZ()) - 90, 1e-9);
  EXPECT_GT(AngleDeg(y_G, Eigen::Vector3d::UnitZ()), 85);
  const Eigen::Vector3d c = plan->X_WG.translation();
  EXPECT_LT(std::hypot(c.x() - 0.6, c.y()), 0.003) << c.transpose();
  // The contacts near the target's height; the fingertips contact_depths_m[0] beyond them.
  const Eigen::Vector3d contacts_mid = 0.5 * (plan->best.contact_a_W + plan->best.contact_b_W);
  EXPECT_NEAR(contacts_mid.z(), 0.05, 0.01);
  EXPECT_TRUE(c.isApprox(contacts_mid + options.contact_depths_m[0] * z_G, 1e-9));
  EXPECT_LT(plan->best.antipodal_deg, 5);
  EXPECT_NEAR(plan->best.width_m, 0.05, 0.003);
  EXPECT_LT(plan->best.target_distance_m, 0.005);
  EXPECT_LT(AngleDeg(z_G, -Eigen::Vector3d::UnitZ()), 1) << "top-down is preferred";
  EXPECT_TRUE(plan->X_WG_pregrasp.translation().isApprox(c - 0.1 * z_G, 1e-12));
  EXPECT_TRUE(plan->X_WG_pregrasp.linear().isApprox(plan->X_WG.linear(), 1e-12));
  EXPECT_NEAR(plan->X_WG.linear().determinant(), 1.0, 1e-9);
  ExpectCollisionFree(*plan, scene.cloud(), options.gripper);
}

TEST(GraspPlannerTest, GraspsABoxAcrossOppositeFaces) {
  Scene scene;
  scene.AddBox({0.6, 0.0}, {0.04, 0.06, 0.05});
  const Eigen::Vector3d target_W(0.6, 0.0, 0.05);  // top centre
  GraspPlannerOptions options;
  auto plan = PlanGrasp(scene.cloud(), target_W, options);
  ASSERT_TRUE(plan.ok()) << plan.status();
  const Eigen::Vector3d y_G = plan->X_WG.linear().col(1);
  // Across one pair of faces, antipodal within a few degrees of the faces' normals.
  const double off_axis =
      std::min(AngleDeg(y_G, Eigen::Vector3d::UnitX()), AngleDeg(y_G, Eigen::Vector3d::UnitY()));
  EXPECT_LT(off_axis, 4) << y_G.transpose();
  const double expected_width = AngleDeg(y_G, Eigen::Vector3d::UnitX()) < 45 ? 0.04 : 0.06;
  EXPECT_NEAR(plan->best.width_m, expected_width, 0.003);
  EXPECT_LT(plan->best.target_distance_m, 0.02);
  ExpectCollisionFree(*plan, scene.cloud(), options.gripper);
}

TEST(GraspPlannerTest, ClutterPrunesCollidingCandidates) {
  const Eigen::Vector3d size(0.04, 0.04, 0.06);
  const Eigen::Vector3d target_W(0.6, -0.02, 0.04);  // on the face toward the -y neighbour
  GraspPlannerOptions options;
  // Alone, the best grasp closes along y, through the target.
  Scene alone;
  alone.AddBox({0.6, 0.0}, size);
  auto free_plan = PlanGrasp(alone.cloud(), target_W, options);
  ASSERT_TRUE(free_plan.ok()) << free_plan.status();
  EXPECT_LT(AngleDeg(free_plan->X_WG.linear().col(1), Eigen::Vector3d::UnitY()), 4);
  // With neighbours 2 cm away on both y sides, the fingers would hit them: closing along x.
  Scene clutter;
  clutter.AddBox({0.6, 0.0}, size);
  clutter.AddBox({0.6, 0.06}, size);
  clutter.AddBox({0.6, -0.06}, size);
  auto plan = PlanGrasp(clutter.cloud(), target_W, options);
  ASSERT_TRUE(plan.ok()) << plan.status();
  EXPECT_GT(plan->cloud_collisions, 0);
  EXPECT_GT(plan->cloud_collisions, free_plan->cloud_collisions);
  EXPECT_LT(AngleDeg(plan->X_WG.linear().col(1), Eigen::Vector3d::UnitX()), 4);
  EXPECT_NEAR(plan->best.width_m, 0.04, 0.003);
  EXPECT_LT(plan->best.target_distance_m, 0.02);
  ExpectCollisionFree(*plan, clutter.cloud(), options.gripper);
  for (const GraspCandidate& candidate : plan->feasible) {
    EXPECT_GT(AngleDeg(candidate.X_WG.linear().col(1), Eigen::Vector3d::UnitY()), 30);
  }
  // Why nothing nearer: the dropped poses of lowest cost, lowest first, cheaper than the plan,
  // each with its reason; a pose stopped in the closing sweep names a cloud point beyond its
  // contacts along the closing axis, within the fingers' width.
  ASSERT_FALSE(plan->nearest_rejected.empty());
  EXPECT_LE(plan->nearest_rejected.size(), 8u);
  EXPECT_LT(plan->nearest_rejected.front().cost, plan->best.cost);
  int closing_sweep = 0;
  for (size_t i = 0; i < plan->nearest_rejected.size(); ++i) {
    const RejectedPose& r = plan->nearest_rejected[i];
    if (i > 0) EXPECT_GE(r.cost, plan->nearest_rejected[i - 1].cost);
    EXPECT_FALSE(r.reason.empty());
    if (r.reason != "cloud: closing sweep") continue;
    ++closing_sweep;
    EXPECT_GT(std::abs(r.blocking_point_G.y()), r.width_m / 2 + options.contact_margin_m);
    EXPECT_LE(std::abs(r.blocking_point_G.x()),
              options.gripper.finger_width_m / 2 + options.collision_margin_m + 1e-9);
  }
  EXPECT_GT(closing_sweep, 0);
}

// A target in the middle of a wide top face: every point within the sample radius is on the top,
// whose normal line leaves through the table, so point seeds find no partner. The target-line
// seeds pinch across the box right under the target.
TEST(GraspPlannerTest, TargetLineSeedsPinchUnderATargetOnAWideTop) {
  Scene scene;
  scene.AddBox({0.6, 0.0}, {0.075, 0.2, 0.03});
  const Eigen::Vector3d target_W(0.6, 0.0, 0.03);
  GraspPlannerOptions point_seeds_only;
  point_seeds_only.axis_directions = 0;
  auto without = PlanGrasp(scene.cloud(), target_W, point_seeds_only);
  EXPECT_EQ(without.status().code(), absl::StatusCode::kNotFound) << without.status();
  GraspPlannerOptions options;
  auto plan = PlanGrasp(scene.cloud(), target_W, options);
  ASSERT_TRUE(plan.ok()) << plan.status();
  // Across the box (x), not along it: the lines' 6 mm normals of this noisy cloud tilt the
  // closing axis by a few degrees.
  EXPECT_LT(AngleDeg(plan->X_WG.linear().col(1), Eigen::Vector3d::UnitX()), 6);
  EXPECT_NEAR(plan->best.width_m, 0.075, 0.004);
  EXPECT_LT(plan->best.target_distance_m, 0.015);  // the deepest line is 12 mm under the top
  ExpectCollisionFree(*plan, scene.cloud(), options.gripper);

  GraspPlannerOptions bad;
  bad.axis_depths_m = {0.2};
  EXPECT_EQ(PlanGrasp(scene.cloud(), target_W, bad).status().code(),
            absl::StatusCode::kInvalidArgument);
}

// A target on the top of a block as wide as the toy train's cars (38 mm): normals over 12 mm
// blend the top face into those of the side faces' first few millimetres, so the target lines'
// pinches just under the top fail the antipodal and pad checks, and the nearest feasible pinch
// is far below the target. The lines' own normals (6 mm) keep the side faces vertical there.
TEST(GraspPlannerTest, TargetLinesUseTheirOwnNormalsJustUnderATopFace) {
  Scene scene;
  scene.AddBox({0.6, 0.0}, {0.038, 0.1, 0.03});
  const Eigen::Vector3d target_W(0.6, 0.0, 0.03);
  GraspPlannerOptions blended;
  blended.line_normal_radius_m = 0;  // the 12 mm normals everywhere
  auto far = PlanGrasp(scene.cloud(), target_W, blended);
  ASSERT_TRUE(far.ok()) << far.status();
  GraspPlannerOptions options;
  ASSERT_EQ(options.line_normal_radius_m, 0.006);
  auto near = PlanGrasp(scene.cloud(), target_W, options);
  ASSERT_TRUE(near.ok()) << near.status();
  EXPECT_GT(far->best.target_distance_m, 0.010);  // 12.2 mm when measured
  EXPECT_LT(near->best.target_distance_m, 0.009);  // 7.4 mm: the 8 mm line
  EXPECT_LT(AngleDeg(near->X_WG.linear().col(1), Eigen::Vector3d::UnitX()), 4);
  EXPECT_NEAR(near->best.width_m, 0.038, 0.004);
  ExpectCollisionFree(*near, scene.cloud(), options.gripper);
}

// A low box (12 mm): with the contacts at the pads' centres the fingertips would go 10 mm
// below the contacts, into the table; the planner falls back to the fingertip depth.
TEST(GraspPlannerTest, FallsBackToAShallowerContactDepthNearTheTable) {
  Scene scene;
  scene.AddBox({0.6, 0.0}, {0.04, 0.04, 0.012});
  const Eigen::Vector3d target_W(0.6, 0.0, 0.012);
  // The box's sides are short: keep them in the cloud (a thin table crop) and estimate their
  // normals at a radius below their height.
  GraspPlannerOptions options;
  options.contact_depths_m = {0.01, 0.0};
  options.table_crop_m = 0.002;
  options.normal_radius_m = 0.006;
  GraspPlannerOptions pad_centre_only = options;
  pad_centre_only.contact_depths_m = {0.01};
  auto deep = PlanGrasp(scene.cloud(), target_W, pad_centre_only);
  EXPECT_EQ(deep.status().code(), absl::StatusCode::kNotFound) << deep.status();
  EXPECT_NE(deep.status().message().find("hit the table"), std::string::npos) << deep.status();
  EXPECT_NE(deep.status().message().find("over 1 contact depths"), std::string::npos)
      << deep.status();
  auto plan = PlanGrasp(scene.cloud(), target_W, options);
  ASSERT_TRUE(plan.ok()) << plan.status();
  EXPECT_EQ(plan->contact_depths_tried, 2);
  const Eigen::Vector3d contacts_mid = 0.5 * (plan->best.contact_a_W + plan->best.contact_b_W);
  EXPECT_TRUE(plan->X_WG.translation().isApprox(contacts_mid, 1e-9));  // depth 0
  EXPECT_GT(contacts_mid.z(), options.table_clearance_m);
  // Across the box: between its 4 cm faces and its 5.7 cm diagonal.
  EXPECT_GT(plan->best.width_m, 0.037);
  EXPECT_LT(plan->best.width_m, 0.058);
  ExpectCollisionFree(*plan, scene.cloud(), options.gripper);
  GraspPlannerOptions bad;
  bad.contact_depths_m = {0.05};  // beyond the 45 mm fingers
  EXPECT_EQ(PlanGrasp(scene.cloud(), target_W, bad).status().code(),
            absl::StatusCode::kInvalidArgument);
}

// A thin wall seen from one side: no seed has a partner on its normal line, so only a wall
// pinch straddles it, the fingers on both sides of the wall at the target, closing across it.
TEST(GraspPlannerTest, WallPinchStraddlesAThinWallSeenFromOneSide) {
  Scene scene;
  scene.AddWallFace(0.6, 0.06, 0.08);
  const Eigen::Vector3d target_W(0.6, 0.0, 0.07);
  GraspPlannerOptions no_walls;
  no_walls.wall_thickness_m = 0;
  auto without = PlanGrasp(scene.cloud(), target_W, no_walls);
  EXPECT_EQ(without.status().code(), absl::StatusCode::kNotFound) << without.status();
  EXPECT_NE(without.status().message().find(" and 0 wall pinches"), std::string::npos)
      << without.status();
  GraspPlannerOptions options;
  auto plan = PlanGrasp(scene.cloud(), target_W, options);
  ASSERT_TRUE(plan.ok()) << plan.status();
  EXPECT_GT(plan->wall_pinches, 0);
  EXPECT_TRUE(plan->best.wall_pinch);
  EXPECT_LT(AngleDeg(plan->X_WG.linear().col(1), Eigen::Vector3d::UnitX()), 10);
  EXPECT_NEAR(plan->best.width_m, options.wall_thickness_m, 1e-6);
  EXPECT_LT(plan->best.target_distance_m, 0.01);
  EXPECT_NEAR(plan->best.cost,
              plan->best.target_distance_m / options.target_distance_scale_m +
                  plan->best.antipodal_deg / options.antipodal_scale_deg +
                  options.approach_weight * plan->best.approach_from_vertical_deg / 90 +
                  options.wall_pinch_cost,
              1e-9);
  ExpectCollisionFree(*plan, scene.cloud(), options.gripper);
  // Every candidate's contacts lie across its closing axis, where the fingers meet the wall,
  // also for target-line pairs of two points side by side on the face.
  for (const GraspCandidate& candidate : plan->feasible) {
    const Eigen::Vector3d across = candidate.contact_b_W - candidate.contact_a_W;
    EXPECT_LT(AngleDeg(across, candidate.X_WG.linear().col(1)), 1.0) << across.transpose();
    EXPECT_NEAR(across.norm(), candidate.width_m, 1e-6);
  }
  GraspPlannerOptions bad;
  bad.wall_thickness_m = -0.001;
  EXPECT_EQ(PlanGrasp(scene.cloud(), target_W, bad).status().code(),
            absl::StatusCode::kInvalidArgument);
}

// A box stands 35 mm behind a thin wall. Fully open (42.5 mm each side), the finger behind the
// wall would land in the box; pre-shaped to the wall's width plus 15 mm a side, it fits between.
TEST(GraspPlannerTest, PreShapedFingersFitBetweenAWallAndItsNeighbour) {
  Scene scene;
  scene.AddWallFace(0.6, 0.06, 0.08);
  scene.AddBox({0.655, 0.0}, {0.04, 0.12, 0.08});  // its -x face at x = 0.635
  const Eigen::Vector3d target_W(0.6, 0.0, 0.07);
  GraspPlannerOptions fully_open;
  fully_open.pre_grasp_clearance_m = 0;
  auto open = PlanGrasp(scene.cloud(), target_W, fully_open);
  if (open.ok()) {
    EXPECT_FALSE(open->best.wall_pinch);
    EXPECT_GT(open->best.target_distance_m, 0.02);
    EXPECT_DOUBLE_EQ(open->best.opening_m, fully_open.gripper.max_opening_m);
  }
  GraspPlannerOptions options;
  auto plan = PlanGrasp(scene.cloud(), target_W, options);
  ASSERT_TRUE(plan.ok()) << plan.status();
  EXPECT_TRUE(plan->best.wall_pinch);
  EXPECT_LT(plan->best.target_distance_m, 0.01);
  EXPECT_NEAR(plan->best.opening_m, plan->best.width_m + 2 * options.pre_grasp_clearance_m, 1e-9);
  ExpectCollisionFree(*plan, scene.cloud(), options.gripper);
  // The fully open gripper at the same pose would be inside the box.
  int inside = 0;
  for (const Eigen::Vector3f& p : scene.cloud()) {
    inside += GripperContains(plan->X_WG, options.gripper, p.cast<double>());
  }
  EXPECT_GT(inside, 0);
}

// Behind the side of a solid there are its other faces: a wall pinch there would put a finger
// through the box's top, so the planner keeps the real pair across the box.
TEST(GraspPlannerTest, WallPinchIsRejectedOnTheSideOfASolid) {
  Scene scene;
  scene.AddBox({0.6, 0.0}, {0.05, 0.05, 0.08});
  const Eigen::Vector3d target_W(0.575, 0.0, 0.06);  // on the -x face
  GraspPlannerOptions options;
  options.sample_radius_m = 0.01;  // seeds on the -x face only
  auto plan = PlanGrasp(scene.cloud(), target_W, options);
  ASSERT_TRUE(plan.ok()) << plan.status();
  EXPECT_GT(plan->wall_pinches, 0);
  for (const GraspCandidate& candidate : plan->feasible) {
    EXPECT_FALSE(candidate.wall_pinch) << candidate.X_WG.translation().transpose();
  }
  EXPECT_NEAR(plan->best.width_m, 0.05, 0.004);
  ExpectCollisionFree(*plan, scene.cloud(), options.gripper);
}

// The far face of a thin wall, where a view saw a sliver of it (0.75 mm either side of y = 0,
// 6 mm behind the seen face, narrow enough to stay out of the fingers' closing path), at
// `tilt_deg` to it, finer sampled than the scene.
void AddFarFaceSliver(Scene* scene, double x0, double height, double tilt_deg,
                      std::vector<Eigen::Vector3f>* cloud) {
  *cloud = scene->cloud();
  const double t = std::tan(tilt_deg * M_PI / 180);
  std::mt19937 rng(5);
  std::normal_distribution<double> noise(0.0, 0.0002);
  for (double y = -0.00075; y <= 0.00075 + 1e-9; y += 0.00025) {
    for (double z = 0.001; z <= height; z += 0.001) {
      cloud->emplace_back(static_cast<float>(x0 + 0.006 - t * y + noise(rng)),
                          static_cast<float>(y), static_cast<float>(z));
    }
  }
}

// Where a view saw the wall's far face, a wall pinch is checked against that face's normal: a
// face 50 degrees off the seen one is no antipodal pinch (the closing axis would be 25 degrees
// off both), a parallel one is.
TEST(GraspPlannerTest, WallPinchUsesTheSeenFarFacesNormal) {
  GraspPlannerOptions options;
  options.axis_directions = 0;     // point seeds only
  options.normal_radius_m = 0.004;  // the faces' normals kept apart
  options.min_width_m = 0.007;      // the sliver, 6 mm behind, is no partner: wall pinches only
  options.wall_thickness_m = 0.006;  // as thick as the sliver says
  options.max_pad_normal_deg = 90;   // step 2c alone (4d's pads, 20 mm wide, meet the sliver)
  // 6 mm in front of the seen face: seeds within 11 mm are on it, none on the sliver.
  const Eigen::Vector3d target_W(0.594, 0.0, 0.07);
  options.sample_radius_m = 0.011;
  // Wall pinches seeded on the seen face right in front of the sliver.
  auto pinches_at_sliver = [](const GraspPlan& plan) {
    int n = 0;
    for (const GraspCandidate& candidate : plan.feasible) {
      n += candidate.wall_pinch && std::abs(candidate.contact_a_W.y()) < 0.002 &&
           candidate.contact_a_W.x() < 0.602;
    }
    return n;
  };
  for (double tilt_deg : {0.0, 50.0}) {
    Scene scene;
    scene.AddWallFace(0.6, 0.06, 0.08);
    std::vector<Eigen::Vector3f> cloud;
    AddFarFaceSliver(&scene, 0.6, 0.08, tilt_deg, &cloud);
    auto plan = PlanGrasp(cloud, target_W, options);
    ASSERT_TRUE(plan.ok()) << "tilt " << tilt_deg << ": " << plan.status();
    if (tilt_deg == 0) {
      EXPECT_GT(pinches_at_sliver(*plan), 0) << "parallel far face";
    } else {
      EXPECT_EQ(pinches_at_sliver(*plan), 0) << "far face " << tilt_deg << " degrees off";
    }
  }
}

// A wall's rim grasped from above: a contact on the rim's last millimetres would meet the pad
// with its tip only. With the pad-support check on, every contact is far enough below the rim
// for the wall to fill 5 mm of the pad; off, the planner takes contacts on the rim itself.
TEST(GraspPlannerTest, PadsHoldAtLeastMinPadSupportOfTheWall) {
  Scene scene;
  scene.AddWallFace(0.6, 0.06, 0.08);
  double rim = 0;
  for (const Eigen::Vector3f& p : scene.cloud()) rim = std::max(rim, static_cast<double>(p.z()));
  const Eigen::Vector3d target_W(0.6, 0.0, rim);
  GraspPlannerOptions options;
  options.contact_depths_m = {0.002};  // fingertips 2 mm past the contacts
  options.max_approach_from_vertical_deg = 10;  // from above
  options.axis_directions = 0;
  double highest_on = -1, highest_off = -1;
  for (double support : {0.0, 0.005}) {
    options.min_pad_support_m = support;
    auto plan = PlanGrasp(scene.cloud(), target_W, options);
    ASSERT_TRUE(plan.ok()) << plan.status();
    for (const GraspCandidate& candidate : plan->feasible) {
      (support > 0 ? highest_on : highest_off) =
          std::max(support > 0 ? highest_on : highest_off, candidate.contact_a_W.z());
    }
    if (support > 0) EXPECT_GT(plan->unsupported, 0);
  }
  // The wall fills the pad from 2 mm below the contact up to the rim: 5 mm needs the contact
  // 3 mm below the rim (less the cloud's 0.5 mm noise and the points' spacing).
  EXPECT_LT(highest_on, rim - 0.0015);
  EXPECT_GT(highest_off, rim - 0.0015);
  GraspPlannerOptions bad;
  bad.min_pad_support_m = 0.03;  // longer than the pad
  EXPECT_EQ(PlanGrasp(scene.cloud(), target_W, bad).status().code(),
            absl::StatusCode::kInvalidArgument);
}

// Depth images of a thin wall (x in [0.600, 0.604], |y| <= 6 cm, z <= 8 cm) on the table,
// rendered from each eye by ray casting (the fused cloud is then only its -x face).
DepthViews RenderWallViews(const std::vector<Eigen::Vector3d>& eyes) {
  DepthViews views;
  views.camera = geometry::PinholeCamera::Carmine().Scaled(0.25);  // 160x120 suffices
  for (const Eigen::Vector3d& eye : eyes) {
    robot::RgbdFrame frame;
    frame.X_WC = geometry::LookAt(eye, {0.6, 0.0, 0.04});
    frame.depth_mm = cv::Mat(views.camera.height(), views.camera.width(), CV_16UC1,
                             cv::Scalar(0));
    for (int v = 0; v < frame.depth_mm.rows; ++v) {
      for (int u = 0; u < frame.depth_mm.cols; ++u) {
        const Eigen::Vector3d ray_C = views.camera.Ray(Eigen::Vector2d(u, v));  // z = 1
        const Eigen::Vector3d d_W = frame.X_WC.linear() * ray_C;
        double best = std::numeric_limits<double>::infinity();
        if (d_W.z() < 0) best = -eye.z() / d_W.z();  // the table
        for (double x : {0.600, 0.604}) {
          const double t = (x - eye.x()) / d_W.x();
          const Eigen::Vector3d p = eye + t * d_W;
          if (t > 0 && std::abs(p.y()) <= 0.06 && p.z() >= 0 && p.z() <= 0.08) {
            best = std::min(best, t);
          }
        }
        if (std::isfinite(best)) {
          frame.depth_mm.at<uint16_t>(v, u) = static_cast<uint16_t>(std::lround(best * 1000));
        }
      }
    }
    views.frames.push_back(frame);
  }
  return views;
}

// A cloud holds only what the views saw. With one low view from the wall's -x side the space
// behind the wall (below the wall's shadow line) was never seen, so the pinch's finger there
// could land in anything: no grasp. A second view from the +x side saw that space empty, and
// the pinch is planned.
TEST(GraspPlannerTest, FingersGoOnlyWhereAViewSawFreeSpace) {
  Scene scene;
  scene.AddWallFace(0.6, 0.06, 0.08);
  const Eigen::Vector3d target_W(0.6, 0.0, 0.04);
  GraspPlannerOptions options;
  options.sample_radius_m = 0.015;  // seeds well below the wall's top
  const DepthViews front = RenderWallViews({{0.3, 0.0, 0.09}});
  auto unseen = PlanGrasp(scene.cloud(), target_W, options, &front);
  ASSERT_EQ(unseen.status().code(), absl::StatusCode::kNotFound) << unseen.status();
  EXPECT_NE(unseen.status().message().find("would go where no view saw"), std::string::npos)
      << unseen.status();
  EXPECT_EQ(unseen.status().message().find(" 0 would go where no view saw"), std::string::npos)
      << unseen.status();
  const DepthViews both = RenderWallViews({{0.3, 0.0, 0.09}, {0.9, 0.0, 0.09}});
  auto plan = PlanGrasp(scene.cloud(), target_W, options, &both);
  ASSERT_TRUE(plan.ok()) << plan.status();
  EXPECT_TRUE(plan->best.wall_pinch);
  EXPECT_LT(plan->best.target_distance_m, 0.01);
  ExpectCollisionFree(*plan, scene.cloud(), options.gripper);
  // The check off: the cloud alone allows the pinch.
  GraspPlannerOptions off = options;
  off.max_unobserved_fraction = 1;
  EXPECT_TRUE(PlanGrasp(scene.cloud(), target_W, off, &front).ok());
  GraspPlannerOptions bad = options;
  bad.max_unobserved_fraction = 1.5;
  EXPECT_EQ(PlanGrasp(scene.cloud(), target_W, bad, &front).status().code(),
            absl::StatusCode::kInvalidArgument);
  DepthViews wrong_size = front;
  wrong_size.frames[0].depth_mm = cv::Mat(10, 10, CV_16UC1, cv::Scalar(500));
  EXPECT_EQ(PlanGrasp(scene.cloud(), target_W, options, &wrong_size).status().code(),
            absl::StatusCode::kInvalidArgument);
}

// A thin box with a ramp on one face, just above the target: the two points' normals (step 4)
// are antipodal, but a pad reaching up over the ramp would first touch its edge, whose surface
// leans off the closing axis (40 degrees; about 20 in the cloud's normals at the edge), and
// slip. With the pad-contact check (step 4d, here at 15 degrees) no feasible grasp's pad reaches
// the ramp's edge on that side; without it, the best one does.
TEST(GraspPlannerTest, PadsThatWouldMeetASlopeFirstAreDropped) {
  Scene scene;
  scene.AddBox({0.6, 0.0}, {0.06, 0.02, 0.06});
  const double ramp_lo = 0.028, ramp_hi = 0.034, protrusion = 0.005;
  scene.AddRamp(0.57, 0.63, 0.01, ramp_lo, ramp_hi, protrusion);
  const Eigen::Vector3d target_W(0.6, 0.01, 0.025);
  GraspPlannerOptions options;
  options.max_approach_from_vertical_deg = 5;  // from above: the pads span a height range
  options.normal_radius_m = 0.005;             // the ramp's own normals
  options.smooth_radius_m = 0;                 // step 1a would round the 6 mm ramp away
  options.contact_margin_m = 0.006;            // the ramp is within the closing sweep's margin
  options.wall_thickness_m = 0;
  options.axis_directions = 0;
  // Whether a candidate closes across the ramp's face (the box's thin way) with a pad reaching
  // over the ramp's edge.
  auto pad_meets_ramp = [&](const GraspCandidate& candidate) {
    const double tip_z = candidate.X_WG.translation().z();
    return AngleDeg(candidate.X_WG.linear().col(1), Eigen::Vector3d::UnitY()) < 30 &&
           tip_z <= ramp_hi &&
           ramp_hi <= tip_z + options.gripper.pad_length_m + options.pad_ray_radius_m;
  };
  options.max_pad_normal_deg = 90;
  auto without = PlanGrasp(scene.cloud(), target_W, options);
  ASSERT_TRUE(without.ok()) << without.status();
  EXPECT_TRUE(pad_meets_ramp(without->best)) << without->X_WG.translation().transpose();
  EXPECT_EQ(without->pad_slips, 0);
  options.max_pad_normal_deg = 15;
  auto with = PlanGrasp(scene.cloud(), target_W, options);
  ASSERT_TRUE(with.ok()) << with.status();
  EXPECT_GT(with->pad_slips, 0);
  for (const GraspCandidate& candidate : with->feasible) {
    EXPECT_FALSE(pad_meets_ramp(candidate))
        << candidate.X_WG.translation().transpose() << ", closing "
        << candidate.X_WG.linear().col(1).transpose() << ", pads " << candidate.pad_normal_deg;
    EXPECT_LE(candidate.pad_normal_deg, 15);
    EXPECT_GT(candidate.pad_rays, 0);
  }
  ExpectCollisionFree(*with, scene.cloud(), options.gripper);
  GraspPlannerOptions bad;
  bad.pad_ray_spacing_m = 0;
  EXPECT_EQ(PlanGrasp(scene.cloud(), target_W, bad).status().code(),
            absl::StatusCode::kInvalidArgument);
}

// Step 1a: a table-top plate seen from above with the sensor's axial noise (1.5 mm along z) at
// the fused cloud's 4 mm spacing comes out flatter, its worst points most, and a cylinder keeps
// its radius (the quadratic fit follows the curvature rather than flattening it). With about
// seven neighbours in 6 mm, a quadratic removes only part of the noise.
TEST(GraspPlannerTest, SmoothingMovesNoisyPointsOntoTheSurface) {
  constexpr double kVoxel = 0.004;
  std::mt19937 rng(7);
  std::normal_distribution<double> axial(0.0, 0.0015);
  std::vector<Eigen::Vector3f> plate, cylinder;
  for (double x = -0.05; x <= 0.05; x += kVoxel) {
    for (double y = -0.05; y <= 0.05; y += kVoxel) plate.emplace_back(x, y, axial(rng));
  }
  const double radius = 0.025;
  for (double z = 0; z <= 0.08; z += kVoxel) {
    for (double a = 0; a < 2 * M_PI; a += kVoxel / radius) {
      const double r = radius + axial(rng);
      cylinder.emplace_back(r * std::cos(a), r * std::sin(a), z);
    }
  }
  // The error's quantile q (0.5: median, 1: the worst) over the points away from the edges,
  // where the fit sees a one-sided neighbourhood.
  auto quantile = [](const std::vector<Eigen::Vector3f>& points, auto&& keep, auto&& error,
                     double q) {
    std::vector<double> errors;
    for (const Eigen::Vector3f& p : points) {
      if (keep(p)) errors.push_back(std::abs(error(p)));
    }
    if (errors.empty()) return std::numeric_limits<double>::infinity();
    std::sort(errors.begin(), errors.end());
    return errors[static_cast<size_t>(q * (errors.size() - 1))];
  };
  auto plate_interior = [](const Eigen::Vector3f& p) {
    return std::abs(p.x()) < 0.04 && std::abs(p.y()) < 0.04;
  };
  auto cylinder_interior = [](const Eigen::Vector3f& p) { return p.z() > 0.01 && p.z() < 0.07; };
  auto height = [](const Eigen::Vector3f& p) { return static_cast<double>(p.z()); };
  auto radial = [&](const Eigen::Vector3f& p) { return std::hypot(p.x(), p.y()) - radius; };

  auto smooth_plate = SmoothPoints(plate, 0.006);
  ASSERT_TRUE(smooth_plate.ok()) << smooth_plate.status();
  EXPECT_GE(smooth_plate->size(), plate.size() * 98 / 100);
  for (double q : {0.5, 0.95, 0.99}) {
    const double before = quantile(plate, plate_interior, height, q);
    const double after = quantile(*smooth_plate, plate_interior, height, q);
    EXPECT_LT(after, 0.85 * before) << "quantile " << q;
  }
  auto smooth_cylinder = SmoothPoints(cylinder, 0.006);
  ASSERT_TRUE(smooth_cylinder.ok()) << smooth_cylinder.status();
  EXPECT_GE(smooth_cylinder->size(), cylinder.size() * 98 / 100);
  double mean_radial = 0;
  int kept = 0;
  for (const Eigen::Vector3f& p : *smooth_cylinder) {
    if (!cylinder_interior(p)) continue;
    mean_radial += radial(p);
    ++kept;
  }
  ASSERT_GT(kept, 0);
  EXPECT_LT(std::abs(mean_radial / kept), 0.0003);  // not shrunk
  EXPECT_LT(quantile(*smooth_cylinder, cylinder_interior, radial, 0.95),
            0.85 * quantile(cylinder, cylinder_interior, radial, 0.95));

  // Two threads: the same points in the same order (PCL hands out chunks of 1,000 points, so
  // a larger plate is split between them).
  std::vector<Eigen::Vector3f> big_plate;
  for (double x = -0.1; x <= 0.1; x += kVoxel) {
    for (double y = -0.1; y <= 0.1; y += kVoxel) big_plate.emplace_back(x, y, axial(rng));
  }
  ASSERT_GT(big_plate.size(), 2000u);
  auto one_thread = SmoothPoints(big_plate, 0.006, 1);
  auto two_threads = SmoothPoints(big_plate, 0.006, 2);
  ASSERT_TRUE(one_thread.ok() && two_threads.ok()) << two_threads.status();
  ASSERT_EQ(two_threads->size(), one_thread->size());
  for (size_t i = 0; i < two_threads->size(); ++i) {
    ASSERT_EQ((*two_threads)[i], (*one_thread)[i]) << i;
  }
  EXPECT_EQ(SmoothPoints(plate, 0.006, 0).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(SmoothPoints(plate, 0).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(SmoothPoints(plate, 0.2).status().code(), absl::StatusCode::kInvalidArgument);
  GraspPlannerOptions bad;
  bad.smooth_radius_m = -0.001;
  EXPECT_EQ(PlanGrasp(plate, Eigen::Vector3d(0, 0, 0.01), bad).status().code(),
            absl::StatusCode::kInvalidArgument);
}

// Step 1a and the normals run on options.threads threads; the plan must not depend on it.
TEST(GraspPlannerTest, ThreadsDoNotChangeThePlan) {
  Scene clutter(7, 0.0015);
  clutter.AddBox({0.6, 0.0}, {0.04, 0.04, 0.06});
  clutter.AddBox({0.6, 0.06}, {0.04, 0.04, 0.06});
  clutter.AddCylinder({0.66, 0.0}, 0.015, 0.09);
  const Eigen::Vector3d target_W(0.6, -0.02, 0.04);
  GraspPlannerOptions options;
  options.threads = 1;
  auto one = PlanGrasp(clutter.cloud(), target_W, options);
  ASSERT_TRUE(one.ok()) << one.status();
  options.threads = 2;
  auto two = PlanGrasp(clutter.cloud(), target_W, options);
  ASSERT_TRUE(two.ok()) << two.status();
  EXPECT_EQ(two->candidates, one->candidates);
  EXPECT_EQ(two->cloud_collisions, one->cloud_collisions);
  EXPECT_EQ(two->pad_slips, one->pad_slips);
  ASSERT_EQ(two->feasible.size(), one->feasible.size());
  for (size_t i = 0; i < one->feasible.size(); ++i) {
    EXPECT_EQ(two->feasible[i].cost, one->feasible[i].cost) << i;
    EXPECT_TRUE((two->feasible[i].X_WG.matrix().array() == one->feasible[i].X_WG.matrix().array())
                    .all())
        << i;
  }
  options.threads = 0;
  EXPECT_EQ(PlanGrasp(clutter.cloud(), target_W, options).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(GraspPlannerTest, NoFeasibleGraspIsAClearError) {
  Scene scene;
  scene.AddBox({0.6, 0.0}, {0.15, 0.15, 0.05});  // wider than the gripper opens, both ways
  auto plan = PlanGrasp(scene.cloud(), {0.6, 0.0, 0.05});
  EXPECT_EQ(plan.status().code(), absl::StatusCode::kNotFound);
  EXPECT_NE(plan.status().message().find("no feasible grasp"), std::string::npos) << plan.status();
  auto nowhere = PlanGrasp(scene.cloud(), {0.6, 0.5, 0.3});
  EXPECT_EQ(nowhere.status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(PlanGrasp(scene.cloud(), {NAN, 0, 0}).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(PointCloudTest, FusesDepthIntoTheWorldAndDownsamples) {
  const geometry::PinholeCamera camera = geometry::PinholeCamera::Carmine().Scaled(0.25);
  robot::RgbdFrame frame;
  frame.X_WC = geometry::LookAt({0.6, 0.0, 0.5}, {0.6, 0.0, 0.0}, Eigen::Vector3d::UnitX());
  frame.depth_mm = cv::Mat(camera.height(), camera.width(), CV_16UC1, cv::Scalar(500));
  frame.depth_mm.at<uint16_t>(0, 0) = 0;  // a hole
  PointCloudOptions options;
  options.voxel_size_m = 0.01;
  auto cloud = FusePointCloud({frame, frame}, camera, options);
  ASSERT_TRUE(cloud.ok()) << cloud.status();
  // The table plane, 0.5 m below the camera: footprint 0.5 * (160 / 133.25) x 0.5 * (120 /
  // 133.25) m, about 0.6 x 0.45 m -> about 60 x 45 voxels of 1 cm.
  EXPECT_GT(cloud->size(), 2200u);
  EXPECT_LT(cloud->size(), 3300u);
  for (const Eigen::Vector3f& p : *cloud) EXPECT_NEAR(p.z(), 0.0, 1e-4);
  options.crop_W =
      Eigen::AlignedBox3d(Eigen::Vector3d(0.5, -0.1, -0.01), Eigen::Vector3d(0.7, 0.1, 0.01));
  auto cropped = FusePointCloud({frame}, camera, options);
  ASSERT_TRUE(cropped.ok());
  EXPECT_LT(cropped->size(), 500u);
  for (const Eigen::Vector3f& p : *cropped) {
    EXPECT_TRUE(options.crop_W->contains(p.cast<double>()));
  }
  robot::RgbdFrame bad = frame;
  bad.depth_mm = cv::Mat(10, 10, CV_16UC1, cv::Scalar(500));
  EXPECT_EQ(FusePointCloud({bad}, camera).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(FusePointCloud({}, camera).status().code(), absl::StatusCode::kInvalidArgument);
}

// The ball crop (what GraspPipeline keeps for the planner) drops the points beyond the radius
// before the voxel grid: every voxel whose points all lie inside keeps its centroid.
TEST(PointCloudTest, BallCropKeepsWholeVoxelsInside) {
  const geometry::PinholeCamera camera = geometry::PinholeCamera::Carmine().Scaled(0.5);
  robot::RgbdFrame frame;
  frame.X_WC = geometry::LookAt({0.6, 0.05, 0.5}, {0.6, 0.0, 0.0}, Eigen::Vector3d::UnitX());
  frame.depth_mm = cv::Mat(camera.height(), camera.width(), CV_16UC1);
  std::mt19937 rng(4);
  std::uniform_int_distribution<int> depth(480, 520);  // a rough surface
  for (int v = 0; v < camera.height(); ++v) {
    for (int u = 0; u < camera.width(); ++u) frame.depth_mm.at<uint16_t>(v, u) = depth(rng);
  }
  PointCloudOptions options;
  auto full = FusePointCloud({frame}, camera, options);
  ASSERT_TRUE(full.ok()) << full.status();
  options.crop_centre_W = Eigen::Vector3d(0.62, 0.01, 0.0);
  options.crop_radius_m = 0.08;
  auto cropped = FusePointCloud({frame}, camera, options);
  ASSERT_TRUE(cropped.ok()) << cropped.status();
  EXPECT_GT(cropped->size(), 100u);
  EXPECT_LT(cropped->size(), full->size() / 2);
  for (const Eigen::Vector3f& p : *cropped) {
    EXPECT_LE((p.cast<double>() - options.crop_centre_W).norm(), options.crop_radius_m + 1e-6);
  }
  // Voxels well inside (their points within 4 mm * sqrt(3) of the centroid): the same
  // centroids, in the same order.
  std::vector<Eigen::Vector3f> inside_full, inside_cropped;
  const double inner = options.crop_radius_m - std::sqrt(3.0) * options.voxel_size_m - 1e-4;
  for (const auto* cloud : {&*full, &*cropped}) {
    for (const Eigen::Vector3f& p : *cloud) {
      if ((p.cast<double>() - options.crop_centre_W).norm() <= inner) {
        (cloud == &*full ? inside_full : inside_cropped).push_back(p);
      }
    }
  }
  ASSERT_EQ(inside_cropped.size(), inside_full.size());
  ASSERT_GT(inside_full.size(), 50u);
  for (size_t i = 0; i < inside_full.size(); ++i) {
    EXPECT_LT((inside_full[i] - inside_cropped[i]).norm(), 1e-6) << i;
  }
  options.crop_radius_m = NAN;
  EXPECT_EQ(FusePointCloud({frame}, camera, options).status().code(),
            absl::StatusCode::kInvalidArgument);
  options.crop_radius_m = 0.1;
  options.crop_centre_W.x() = INFINITY;
  EXPECT_EQ(FusePointCloud({frame}, camera, options).status().code(),
            absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace don::grasp
