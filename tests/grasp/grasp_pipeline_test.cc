#include "core/grasp/grasp_pipeline.h"

#include <array>
#include <cstdio>
#include <limits>
#include <string>

#include "core/common/status_macros.h"
#include "core/sim_robot/sim_robot.h"
#include "core/sim/surface_lookup.h"
#include "core/sim/world.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/common/test_meshes.h"

namespace don::grasp {
namespace {

using geometry::RigidTransform;

using don::testing::MakeCylinder;

std::string FormatVector(const Eigen::Vector3d& v) {
  char text[64];
  std::snprintf(text, sizeof(text), "(%.3f, %.3f, %.3f)", v.x(), v.y(), v.z());
  return text;
}

constexpr double kThreshold = 0.004;  // ground-truth "descriptor distance": metres on the surface

// The pixel of object 1 (among `mask`'s nonzero pixels; empty: all) whose undeformed surface
// point is nearest target_O; its "distance" is that 3D distance in metres (+infinity: none).
PixelMatch NearestSurfacePixel(const sim::RenderOutput& truth, const Eigen::Vector3d& target_O,
                               const cv::Mat& mask) {
  PixelMatch best;
  best.distance = std::numeric_limits<double>::infinity();
  if (const auto pixel = sim::NearestSurfacePixel(truth, 1, target_O, mask)) {
    best.uv = pixel->uv;
    best.distance = pixel->distance_m;
  }
  return best;
}

class GraspPipelineTest : public ::testing::Test {
 protected:
  void SetUp() override {
    auto world = sim::SimWorld::Create().value();
    X_WO_.translation() = world->workspace_centre_W();
    ASSERT_TRUE(world->AddObject(MakeCylinder(), X_WO_).ok());
    ASSERT_TRUE(world->Commit().ok());
    robot::SimRobotOptions options;
    options.camera = geometry::PinholeCamera::Carmine().Scaled(0.5);
    robot_ = robot::SimRobot::Create(std::move(world), options).value();
  }

  // Views at 0.45 m from the object, 40 degrees up, from azimuths around the -x side.
  std::vector<RigidTransform> Viewpoints(const std::vector<double>& azimuths_deg) const {
    const Eigen::Vector3d look_at = X_WO_.translation() + Eigen::Vector3d(0, 0, 0.04);
    std::vector<RigidTransform> views;
    for (double azimuth_deg : azimuths_deg) {
      const double a = azimuth_deg * M_PI / 180, e = 40 * M_PI / 180;
      views.push_back(
          geometry::LookAt(look_at + 0.45 * Eigen::Vector3d(-std::cos(a) * std::cos(e),
                                                            std::sin(a) * std::cos(e), std::sin(e)),
                           look_at));
    }
    return views;
  }

  // Three views of the target's side and one from behind, ground-truth threshold.
  GraspPipelineOptions RetryOptions(int max_attempts) const {
    GraspPipelineOptions options;
    options.viewpoints_X_WC = Viewpoints({-50, 0, 50, 180});
    options.match_threshold = kThreshold;
    options.max_attempts = max_attempts;
    return options;
  }

  // Test-only matcher from simulator ground truth (NearestSurfacePixel).
  Matcher GroundTruthMatcher(const Eigen::Vector3d& target_O) {
    return [this, target_O](const cv::Mat&, const cv::Mat&) -> absl::StatusOr<PixelMatch> {
      return NearestSurfacePixel(robot_->last_ground_truth(), target_O, cv::Mat());
    };
  }

  RigidTransform X_WO_ = RigidTransform::Identity();
  std::unique_ptr<robot::SimRobot> robot_;
};

// Targets on the side that faces the three front views (24-gon faces: 0.99 of the radius).
class GraspPipelineTargetTest : public GraspPipelineTest,
                                public ::testing::WithParamInterface<Eigen::Vector3d> {};

TEST_P(GraspPipelineTargetTest, FindsAndGraspsTheTargetPoint) {
  const Eigen::Vector3d target_O = GetParam();
  const Eigen::Vector3d target_W = X_WO_ * target_O;
  GraspPipelineOptions options;
  // Three views see the target; the last one, from behind, sees the far side (which the
  // antipodal grasp through the target needs) but no match under the threshold.
  options.viewpoints_X_WC = Viewpoints({-50, 0, 50, 180});
  options.match_threshold = kThreshold;
  auto pipeline = GraspPipeline::Create(options);
  ASSERT_TRUE(pipeline.ok()) << pipeline.status();
  auto outcome = pipeline->Run(*robot_, GroundTruthMatcher(target_O));
  ASSERT_TRUE(outcome.ok()) << outcome.status();
  ASSERT_EQ(outcome->result, GraspPointResult::kMatchFound)
      << GraspPointResultName(outcome->result) << ": " << outcome->detail;
  ASSERT_EQ(outcome->views.size(), 4u);
  for (int i = 0; i < 3; ++i) {
    EXPECT_TRUE(outcome->views[i].accepted) << i;
    EXPECT_TRUE(outcome->views[i].p_W_depth.has_value()) << outcome->views[i].depth_detail;
  }
  EXPECT_FALSE(outcome->views[3].accepted);
  EXPECT_LT((outcome->p_W - target_W).norm(), 0.006) << outcome->p_W.transpose();
  EXPECT_EQ(outcome->point->inlier_views.size(), 3u);
  const GraspCandidate& best = outcome->plan->best;
  std::printf(
      "grasp: centre %s, closing %s, approach %s, width %.1f mm, antipodal %.1f deg, "
      "target distance %.1f mm; %d seeds, %d candidates, %d feasible\n",
      FormatVector(outcome->X_WG.translation()).c_str(),
      FormatVector(outcome->X_WG.linear().col(1)).c_str(),
      FormatVector(outcome->X_WG.linear().col(2)).c_str(), best.width_m * 1e3, best.antipodal_deg,
      best.target_distance_m * 1e3, outcome->plan->seeds, outcome->plan->candidates,
      static_cast<int>(outcome->plan->feasible.size()));
  ASSERT_TRUE(outcome->executed);
  const robot::GraspOutcome& grasp = outcome->grasp;
  EXPECT_TRUE(grasp.held) << grasp.detail;
  EXPECT_EQ(grasp.object_instance_id, 1);
  // The finger contacts lie at midpoint +- width/2 along the closing axis; the nearer one is
  // within 2 cm of the target.
  const Eigen::Vector3d y_G = outcome->X_WG.linear().col(1);
  const double nearer_contact_m =
      std::min((grasp.contact_midpoint_W + grasp.width_m / 2 * y_G - target_W).norm(),
               (grasp.contact_midpoint_W - grasp.width_m / 2 * y_G - target_W).norm());
  EXPECT_LT(nearer_contact_m, 0.02);
  std::printf(
      "p_W error %.1f mm (std dev %.1f mm), nearer contact %.1f mm from the target, "
      "latency: capture %.3f s, matching %.3f s, triangulation %.4f s, planning %.3f s\n",
      (outcome->p_W - target_W).norm() * 1e3, outcome->point->std_dev_m * 1e3,
      nearer_contact_m * 1e3, outcome->latency.capture_s, outcome->latency.matching_s,
      outcome->latency.triangulation_s, outcome->latency.planning_s);
}

INSTANTIATE_TEST_SUITE_P(SidePoints, GraspPipelineTargetTest,
                         ::testing::Values(Eigen::Vector3d(-0.025, 0.0,
                                                           0.05),  // facing -x, 5 cm up
                                           Eigen::Vector3d(0.99 * 0.025 * std::cos(2.88),
                                                           0.99 * 0.025 * std::sin(2.88), 0.03),
                                           Eigen::Vector3d(0.99 * 0.025 * std::cos(3.4),
                                                           0.99 * 0.025 * std::sin(3.4), 0.07)));

// The planner's cloud cropped to what it uses (the default) gives the plan of the whole scene's
// cloud, on the same frames (same sensor noise).
TEST_F(GraspPipelineTest, CroppedCloudGivesTheWholeCloudsPlan) {
  const Eigen::Vector3d target_O(-0.025, 0.0, 0.05);
  GraspPipelineOptions options;
  options.viewpoints_X_WC = Viewpoints({-50, 0, 50, 180});
  options.match_threshold = kThreshold;
  options.execute = false;
  std::vector<GraspPointOutcome> outcomes;
  for (bool crop : {false, true}) {
    options.crop_cloud_to_planner = crop;
    robot_->ReseedNoise(5);
    auto pipeline = GraspPipeline::Create(options);
    ASSERT_TRUE(pipeline.ok()) << pipeline.status();
    auto outcome = pipeline->Run(*robot_, GroundTruthMatcher(target_O));
    ASSERT_TRUE(outcome.ok()) << outcome.status();
    ASSERT_EQ(outcome->result, GraspPointResult::kMatchFound) << outcome->detail;
    outcomes.push_back(*std::move(outcome));
  }
  const GraspPointOutcome &whole = outcomes[0], &cropped = outcomes[1];
  EXPECT_LT(cropped.cloud_W.size(), whole.cloud_W.size() / 2);
  EXPECT_LT((cropped.X_WG.matrix() - whole.X_WG.matrix()).norm(), 1e-4);
  EXPECT_NEAR(cropped.plan->best.cost, whole.plan->best.cost, 1e-4);
  EXPECT_EQ(cropped.plan->feasible.size(), whole.plan->feasible.size());
  // Within the planner's radius of the point and above the table, both clouds have as many
  // points.
  const double radius = PlannerCloudRadius(options.planner);
  int near_whole = 0, near_cropped = 0;
  for (const Eigen::Vector3f& p : whole.cloud_W) {
    near_whole += (p.cast<double>() - whole.p_W).norm() <= radius &&
                  p.z() >= options.planner.table_height_m + options.planner.table_crop_m;
  }
  for (const Eigen::Vector3f& p : cropped.cloud_W) {
    near_cropped += (p.cast<double>() - cropped.p_W).norm() <= radius &&
                    p.z() >= options.planner.table_height_m + options.planner.table_crop_m;
  }
  EXPECT_EQ(near_cropped, near_whole);
}

TEST_F(GraspPipelineTest, ReportsNoMatchWithoutMovingTheGripper) {
  GraspPipelineOptions options;
  options.viewpoints_X_WC = Viewpoints({-20, 20});
  options.match_threshold = kThreshold;
  auto pipeline = GraspPipeline::Create(options);
  ASSERT_TRUE(pipeline.ok());
  // A point that is not on the object (2 cm outside it): nothing matches under the threshold.
  auto outcome = pipeline->Run(*robot_, GroundTruthMatcher({-0.045, 0.0, 0.05}));
  ASSERT_TRUE(outcome.ok()) << outcome.status();
  EXPECT_EQ(outcome->result, GraspPointResult::kNoMatch);
  EXPECT_FALSE(outcome->executed);
  EXPECT_FALSE(robot_->Status()->gripper_closed);
  EXPECT_NE(outcome->detail.find("no match"), std::string::npos) << outcome->detail;
}

TEST_F(GraspPipelineTest, ReportsNoMatchWhenTheViewsMatchesDisagree) {
  // Every view "matches" well under the threshold, but at a different place each time (as when
  // the target is absent and each view picks whatever looks most alike): no two views agree on
  // a 3D point, so the target is not found and nothing is grasped.
  GraspPipelineOptions options;
  options.viewpoints_X_WC = Viewpoints({-40, 0, 40});
  options.match_threshold = kThreshold;
  auto pipeline = GraspPipeline::Create(options);
  ASSERT_TRUE(pipeline.ok());
  int view = 0;
  Matcher scattered = [&](const cv::Mat& rgb, const cv::Mat&) -> absl::StatusOr<PixelMatch> {
    PixelMatch match;
    match.uv = Eigen::Vector2d(0.15 * rgb.cols + 0.35 * rgb.cols * view, 0.8 * rgb.rows);
    match.distance = 0.0;
    // What the matcher says its network took: at most the time it really spent (none here).
    match.inference_s = view == 0 ? 10.0 : 0.0;
    ++view;
    return match;
  };
  auto outcome = pipeline->Run(*robot_, scattered);
  ASSERT_TRUE(outcome.ok()) << outcome.status();
  // The inference stage is the matcher's own account, capped at the matcher's time.
  EXPECT_GT(outcome->latency.inference_s, 0.0);
  EXPECT_LT(outcome->latency.inference_s, 1.0);
  EXPECT_GE(outcome->latency.matching_s, 0.0);
  EXPECT_EQ(outcome->result, GraspPointResult::kNoMatch) << outcome->detail;
  EXPECT_NE(outcome->detail.find("agree"), std::string::npos) << outcome->detail;
  EXPECT_FALSE(outcome->executed);
  // Accepting a single view restores the old behaviour: it goes on to plan a grasp.
  options.min_agreeing_views = 1;
  auto lenient = GraspPipeline::Create(options);
  ASSERT_TRUE(lenient.ok());
  view = 0;
  auto single = lenient->Run(*robot_, scattered);
  ASSERT_TRUE(single.ok()) << single.status();
  EXPECT_NE(single->result, GraspPointResult::kNoMatch) << single->detail;
}

TEST_F(GraspPipelineTest, ReportsDepthInvalidForOneViewWithoutDepth) {
  GraspPipelineOptions options;
  // Looking horizontally: the top image row sees the sky (no depth).
  options.viewpoints_X_WC = {geometry::LookAt({0.2, 0, 0.3}, {1.0, 0, 0.3})};
  options.match_threshold = 1.0;  // (search_min_height_m 0 by default: the sky is searched too)
  auto pipeline = GraspPipeline::Create(options);
  ASSERT_TRUE(pipeline.ok());
  auto outcome = pipeline->Run(
      *robot_, [](const cv::Mat& rgb, const cv::Mat& search_mask) -> absl::StatusOr<PixelMatch> {
        EXPECT_TRUE(search_mask.empty());
        return PixelMatch{Eigen::Vector2d(rgb.cols / 2, 2), 0.1};
      });
  ASSERT_TRUE(outcome.ok()) << outcome.status();
  EXPECT_EQ(outcome->result, GraspPointResult::kDepthInvalid) << outcome->detail;
  EXPECT_FALSE(outcome->views[0].p_W_depth.has_value());
  EXPECT_NE(outcome->views[0].depth_detail.find("depth invalid"), std::string::npos);
}

TEST_F(GraspPipelineTest, SearchesOnlyAboveTheTable) {
  GraspPipelineOptions options;
  options.viewpoints_X_WC = Viewpoints({-50, 0, 50});
  options.match_threshold = kThreshold;
  options.search_min_height_m = 0.006;
  auto pipeline = GraspPipeline::Create(options);
  ASSERT_TRUE(pipeline.ok());
  // The mask the matcher gets covers the cylinder and leaves out the table (ground truth).
  int calls = 0;
  auto outcome = pipeline->Run(
      *robot_, [&](const cv::Mat& rgb, const cv::Mat& search_mask) -> absl::StatusOr<PixelMatch> {
        ++calls;
        EXPECT_EQ(search_mask.type(), CV_8UC1);
        EXPECT_EQ(search_mask.size(), rgb.size());
        const cv::Mat& instance = robot_->last_ground_truth().instance;
        int on_mask = 0, on_object = 0, both = 0;
        for (int v = 0; v < rgb.rows; ++v)
          for (int u = 0; u < rgb.cols; ++u) {
            const bool m = search_mask.at<uint8_t>(v, u) != 0;
            const bool o = instance.at<uint16_t>(v, u) == 1;
            on_mask += m;
            on_object += o;
            both += m && o;
          }
        EXPECT_GT(on_object, 500);
        EXPECT_GT(both, 0.9 * on_mask);    // what it searches is the object
        EXPECT_GT(both, 0.8 * on_object);  // and most of the object (not its bottom rim)
        PixelMatch match;
        match.uv = Eigen::Vector2d(rgb.cols / 2, rgb.rows / 2);
        match.distance = 1.0;  // over the threshold: no match
        return match;
      });
  ASSERT_TRUE(outcome.ok()) << outcome.status();
  EXPECT_EQ(calls, 3);
  for (const ViewMatch& view : outcome->views) EXPECT_GT(view.search_pixels, 500);
  EXPECT_NE(outcome->detail.find("over 3 searched views"), std::string::npos) << outcome->detail;

  // With the table taken 1 m higher nothing stands above it: no view is searched.
  options.planner.table_height_m = 1.0;
  auto high = GraspPipeline::Create(options);
  ASSERT_TRUE(high.ok());
  calls = 0;
  auto nothing =
      high->Run(*robot_, [&](const cv::Mat&, const cv::Mat&) -> absl::StatusOr<PixelMatch> {
        ++calls;
        return PixelMatch{};
      });
  ASSERT_TRUE(nothing.ok()) << nothing.status();
  EXPECT_EQ(calls, 0);
  EXPECT_EQ(nothing->result, GraspPointResult::kNoMatch);
  EXPECT_NE(nothing->detail.find("no view has an object above the table"), std::string::npos)
      << nothing->detail;
  for (const ViewMatch& view : nothing->views) {
    EXPECT_EQ(view.search_pixels, 0);
    EXPECT_FALSE(view.accepted);
  }
}

TEST_F(GraspPipelineTest, VotingFindsTheTargetThatTwoViewsMatchElsewhere) {
  // Views 0 and 1 see a decoy 4 cm below the target that they match better than the target
  // itself (as an unseen shoe's toe can look more like the reference heel than its heel does);
  // view 2 matches the target; view 3, from behind, sees neither. The cost is the ground-truth
  // distance to the target, plus 4 mm in views 0 and 1, where near the decoy it is half the
  // distance to the decoy; the threshold is 2 cm. The two decoy matches agree, so without voting the point is the
  // decoy; voting sums every view's cost at each candidate and finds the target.
  const Eigen::Vector3d target_O(-0.025, 0.0, 0.06), decoy_O(-0.025, 0.0, 0.02);
  const Eigen::Vector3d target_W = X_WO_ * target_O, decoy_W = X_WO_ * decoy_O;
  GraspPipelineOptions options;
  options.viewpoints_X_WC = Viewpoints({-50, 0, 50, 180});
  options.match_threshold = 0.02;
  options.execute = false;
  options.vote.enabled = false;
  int view = 0;
  Matcher decoyed = [&](const cv::Mat&, const cv::Mat&) -> absl::StatusOr<PixelMatch> {
    const sim::RenderOutput& truth = robot_->last_ground_truth();
    PixelMatch best;
    best.distance = std::numeric_limits<double>::infinity();
    best.cost_map = cv::Mat(truth.instance.size(), CV_32FC1,
                            cv::Scalar(std::numeric_limits<float>::infinity()));
    for (int v = 0; v < truth.instance.rows; ++v) {
      for (int u = 0; u < truth.instance.cols; ++u) {
        if (truth.instance.at<uint16_t>(v, u) != 1) continue;
        const cv::Vec3f s = truth.surface_O.at<cv::Vec3f>(v, u);
        const Eigen::Vector3d p_O(s[0], s[1], s[2]);
        double d = (p_O - target_O).norm();
        if (view < 2) d = std::min(d + 0.004, 0.5 * (p_O - decoy_O).norm());
        best.cost_map.at<float>(v, u) = static_cast<float>(d);
        if (d < best.distance) {
          best.distance = d;
          best.uv = Eigen::Vector2d(u, v);
        }
      }
    }
    ++view;
    return best;
  };
  auto own = GraspPipeline::Create(options)->Run(*robot_, decoyed);
  ASSERT_TRUE(own.ok()) << own.status();
  ASSERT_EQ(own->result, GraspPointResult::kMatchFound) << own->detail;
  EXPECT_LT((own->p_W - decoy_W).norm(), 0.006) << own->p_W.transpose();
  EXPECT_FALSE(own->vote.has_value());

  options.vote.enabled = true;
  // The radii are for 640 x 480 images; these are 320 x 240.
  options.vote.candidate_separation_px = 12;
  options.vote.search_radius_px = 6;
  options.vote.support_radius_px = 12;
  view = 0;
  auto voted = GraspPipeline::Create(options)->Run(*robot_, decoyed);
  ASSERT_TRUE(voted.ok()) << voted.status();
  ASSERT_EQ(voted->result, GraspPointResult::kMatchFound) << voted->detail;
  EXPECT_LT((voted->p_W - target_W).norm(), 0.006) << voted->p_W.transpose();
  ASSERT_TRUE(voted->vote.has_value());
  // Views 0 and 1 now triangulate a pixel at the target, far from their own (decoy) match.
  for (int i = 0; i < 2; ++i) {
    ASSERT_TRUE(voted->views[i].voted_uv.has_value()) << i;
    EXPECT_GT((*voted->views[i].voted_uv - voted->views[i].match.uv).norm(), 10.0) << i;
  }
  EXPECT_GE(voted->point->inlier_views.size(), 3u);
  // From behind the target is hidden: that view does not vote.
  EXPECT_FALSE(voted->views[3].voted_uv.has_value());
}

// A box of size (x, y, z) standing on the table, its origin at the bottom face's centre.
std::shared_ptr<sim::ObjectModel> MakeBox(const Eigen::Vector3f& size) {
  auto model = std::make_shared<sim::ObjectModel>();
  model->name = "test_box";
  model->category = "other";
  sim::TriangleMesh& mesh = model->mesh;
  for (int i = 0; i < 8; ++i) {  // bit 0: x, bit 1: y, bit 2: z
    mesh.vertices.emplace_back((i & 1 ? 0.5f : -0.5f) * size.x(), (i & 2 ? 0.5f : -0.5f) * size.y(),
                               i & 4 ? size.z() : 0.f);
  }
  // Counter-clockwise seen from outside.
  for (const auto& [a, b, c] : std::vector<std::array<int, 3>>{{0, 2, 3}, {0, 3, 1}, {4, 5, 7},
                                                               {4, 7, 6}, {0, 4, 6}, {0, 6, 2},
                                                               {1, 3, 7}, {1, 7, 5}, {0, 1, 5},
                                                               {0, 5, 4}, {2, 6, 7}, {2, 7, 3}}) {
    mesh.triangles.emplace_back(a, b, c);
  }
  mesh.triangle_materials.assign(mesh.triangles.size(), 0);
  mesh.materials.push_back(sim::Material{});
  return model;
}

TEST_F(GraspPipelineTest, AlternativePointsPlanAtTheNextPointWhereTheBestHasNoGrasp) {
  // Beside the cylinder a slab 16 x 16 x 3 cm, whose top centre no grasp reaches (wider than the
  // gripper opens, far from its edges). The matcher's cost is the ground-truth distance to the
  // slab's top centre plus 1 mm on the slab, and the distance to the target on the cylinder,
  // plus 6 mm in views 0 and 1: views 0 and 1 match the slab, views 2-4 the target, and the
  // vote (the slab costs 1 mm in every view) elects the slab, which two views support. Without
  // alternative points that is NO_GRASP; with one, the target (supported by three views) is
  // planned, as when an unseen shoe's toe wins the vote over its heel collar.
  auto world = sim::SimWorld::Create().value();
  RigidTransform X_WO = RigidTransform::Identity(), X_WS = RigidTransform::Identity();
  X_WO.translation() = world->workspace_centre_W();
  X_WS.translation() = world->workspace_centre_W() + Eigen::Vector3d(0.03, 0.15, 0);
  ASSERT_TRUE(world->AddObject(MakeCylinder(), X_WO).ok());
  ASSERT_TRUE(world->AddObject(MakeBox(Eigen::Vector3f(0.16f, 0.16f, 0.03f)), X_WS).ok());
  ASSERT_TRUE(world->Commit().ok());
  robot::SimRobotOptions robot_options;
  robot_options.camera = geometry::PinholeCamera::Carmine().Scaled(0.5);
  auto robot = robot::SimRobot::Create(std::move(world), robot_options).value();
  const Eigen::Vector3d target_O(-0.025, 0.0, 0.05), decoy_S(0, 0, 0.03);
  const Eigen::Vector3d target_W = X_WO * target_O, decoy_W = X_WS * decoy_S;
  GraspPipelineOptions options;
  options.viewpoints_X_WC = Viewpoints({-50, -25, 0, 25, 50});
  options.match_threshold = 0.02;
  options.execute = false;
  // The radii are for 640 x 480 images; these are 320 x 240.
  options.vote.candidate_separation_px = 12;
  options.vote.search_radius_px = 6;
  options.vote.support_radius_px = 12;
  options.alternative_points = 0;
  int view = 0;
  Matcher matcher = [&](const cv::Mat&, const cv::Mat&) -> absl::StatusOr<PixelMatch> {
    const sim::RenderOutput& truth = robot->last_ground_truth();
    PixelMatch best;
    best.distance = std::numeric_limits<double>::infinity();
    best.cost_map = cv::Mat(truth.instance.size(), CV_32FC1,
                            cv::Scalar(std::numeric_limits<float>::infinity()));
    for (int v = 0; v < truth.instance.rows; ++v) {
      for (int u = 0; u < truth.instance.cols; ++u) {
        const int instance = truth.instance.at<uint16_t>(v, u);
        if (instance != 1 && instance != 2) continue;
        const cv::Vec3f s = truth.surface_O.at<cv::Vec3f>(v, u);
        const Eigen::Vector3d p(s[0], s[1], s[2]);
        const double d = instance == 2 ? (p - decoy_S).norm() + 0.001
                                       : (p - target_O).norm() + (view % 5 < 2 ? 0.006 : 0.0);
        best.cost_map.at<float>(v, u) = static_cast<float>(d);
        if (d < best.distance) {
          best.distance = d;
          best.uv = Eigen::Vector2d(u, v);
        }
      }
    }
    ++view;
    return best;
  };
  robot->ReseedNoise(5);  // the same captures in every run
  auto plain = GraspPipeline::Create(options)->Run(*robot, matcher);
  ASSERT_TRUE(plain.ok()) << plain.status();
  ASSERT_EQ(plain->result, GraspPointResult::kNoGrasp) << plain->detail;
  EXPECT_LT((plain->p_W - decoy_W).norm(), 0.01) << plain->p_W.transpose();
  EXPECT_TRUE(plain->points_without_grasp.empty());

  options.alternative_points = 1;
  view = 0;
  robot->ReseedNoise(5);
  auto alternative = GraspPipeline::Create(options)->Run(*robot, matcher);
  ASSERT_TRUE(alternative.ok()) << alternative.status();
  ASSERT_EQ(alternative->result, GraspPointResult::kMatchFound) << alternative->detail;
  EXPECT_EQ(alternative->detail, "");
  EXPECT_LT((alternative->p_W - target_W).norm(), 0.006) << alternative->p_W.transpose();
  ASSERT_EQ(alternative->points_without_grasp.size(), 1u);
  EXPECT_LT((alternative->points_without_grasp[0].p_W - decoy_W).norm(), 0.01);
  EXPECT_EQ(alternative->points_without_grasp[0].detail, plain->detail);
  ASSERT_TRUE(alternative->plan.has_value());
  EXPECT_LT((alternative->plan->best.contact_a_W - target_W).norm(), 0.04);

  // With an exclusion radius wider than the two points' distance no alternative is left: the
  // slab's NO_GRASP, as without alternatives.
  options.alternative_exclusion_m = 0.5;
  view = 0;
  robot->ReseedNoise(5);
  auto none_left = GraspPipeline::Create(options)->Run(*robot, matcher);
  ASSERT_TRUE(none_left.ok()) << none_left.status();
  EXPECT_EQ(none_left->result, GraspPointResult::kNoGrasp);
  EXPECT_LT((none_left->p_W - decoy_W).norm(), 0.01);
  EXPECT_EQ(none_left->detail, plain->detail);
  ASSERT_EQ(none_left->points_without_grasp.size(), 1u);
}

// The look-closer tests' matcher: in the call-th image, the pixel among the search mask's whose
// surface point is nearest targets_O[min(call, last)].
Matcher SequenceMatcher(const robot::SimRobot& robot, std::vector<Eigen::Vector3d> targets_O,
                        int* call, std::vector<cv::Mat>* masks) {
  return [&robot, targets_O, call, masks](const cv::Mat&,
                                          const cv::Mat& mask) -> absl::StatusOr<PixelMatch> {
    const Eigen::Vector3d& target_O =
        targets_O[std::min<size_t>(static_cast<size_t>(*call), targets_O.size() - 1)];
    ++*call;
    masks->push_back(mask.clone());
    return NearestSurfacePixel(robot.last_ground_truth(), target_O, mask);
  };
}

TEST_F(GraspPipelineTest, LookingCloserFindsTheTargetTheSearchViewsMatchedBeside) {
  // The search views all match a point 9 mm above the target (as a class-general model's
  // matches scatter around the keypoint); the close view, searching within 2 cm of the located
  // point, matches the target itself.
  const Eigen::Vector3d target_O(-0.025, 0.0, 0.05), beside_O(-0.025, 0.0, 0.059);
  const Eigen::Vector3d target_W = X_WO_ * target_O;
  GraspPipelineOptions options;
  options.viewpoints_X_WC = Viewpoints({-50, 0, 50, 180});
  options.match_threshold = kThreshold;
  options.execute = false;
  options.vote.enabled = false;
  int call = 0;
  std::vector<cv::Mat> masks;
  robot_->ReseedNoise(7);  // both runs see the same sensor noise in the search views
  auto before = GraspPipeline::Create(options)->Run(
      *robot_, SequenceMatcher(*robot_, {beside_O}, &call, &masks));
  ASSERT_TRUE(before.ok()) << before.status();
  ASSERT_EQ(before->result, GraspPointResult::kMatchFound) << before->detail;
  EXPECT_GT((before->p_W - target_W).norm(), 0.007) << before->p_W.transpose();
  EXPECT_FALSE(before->closer.has_value());
  EXPECT_EQ(call, 4);

  options.look_closer.enabled = true;
  call = 0;
  masks.clear();
  robot_->ReseedNoise(7);
  auto closer = GraspPipeline::Create(options)->Run(
      *robot_, SequenceMatcher(*robot_, {beside_O, beside_O, beside_O, beside_O, target_O},
                               &call, &masks));
  ASSERT_TRUE(closer.ok()) << closer.status();
  ASSERT_EQ(closer->result, GraspPointResult::kMatchFound) << closer->detail;
  ASSERT_EQ(call, 5);
  ASSERT_TRUE(closer->closer.has_value());
  const LookCloserView& view = *closer->closer;
  EXPECT_TRUE(view.used) << view.detail;
  ASSERT_TRUE(view.p_W_depth.has_value());
  EXPECT_LT((closer->p_W - target_W).norm(), 0.005) << closer->p_W.transpose();
  EXPECT_LT((closer->p_W - target_W).norm(), (before->p_W - target_W).norm() - 0.003);
  EXPECT_LT((view.p_W_before - before->p_W).norm(), 1e-9);
  // The close view looks at the located point from distance_m, and searches a disk around it.
  EXPECT_NEAR((view.X_WC.translation() - view.p_W_before).norm(), options.look_closer.distance_m,
              1e-6);
  const Eigen::Vector2d centre =
      robot_->camera().Project(view.X_WC.inverse() * view.p_W_before);
  ASSERT_EQ(masks.size(), 5u);
  const cv::Mat& mask = masks.back();
  ASSERT_FALSE(mask.empty());
  EXPECT_GT(mask.at<uint8_t>(static_cast<int>(centre.y()), static_cast<int>(centre.x())), 0);
  const double radius_px = robot_->camera().fx() * options.look_closer.search_radius_m /
                           options.look_closer.distance_m;
  EXPECT_EQ(mask.at<uint8_t>(static_cast<int>(centre.y()),
                             static_cast<int>(centre.x() + radius_px + 3)),
            0);
  // Not fused by default: the cloud is the search views'.
  EXPECT_EQ(closer->cloud_W.size(), before->cloud_W.size());
}

TEST_F(GraspPipelineTest, LookingCloserKeepsThePointWhenTheCloseMatchIsFarFromIt) {
  // The close view's matcher ignores its search disk and matches 4 cm below the located point:
  // farther than max_move_m, so the located point stays.
  const Eigen::Vector3d target_O(-0.025, 0.0, 0.06), below_O(-0.025, 0.0, 0.02);
  GraspPipelineOptions options;
  options.viewpoints_X_WC = Viewpoints({-50, 0, 50, 180});
  options.match_threshold = kThreshold;
  options.execute = false;
  options.vote.enabled = false;
  options.look_closer.enabled = true;
  int call = 0;
  std::vector<cv::Mat> masks;
  const Matcher unmasked = [&](const cv::Mat& rgb, const cv::Mat&) {
    return SequenceMatcher(*robot_, {target_O, target_O, target_O, target_O, below_O}, &call,
                           &masks)(rgb, cv::Mat());
  };
  auto outcome = GraspPipeline::Create(options)->Run(*robot_, unmasked);
  ASSERT_TRUE(outcome.ok()) << outcome.status();
  ASSERT_EQ(outcome->result, GraspPointResult::kMatchFound) << outcome->detail;
  ASSERT_TRUE(outcome->closer.has_value());
  EXPECT_FALSE(outcome->closer->used);
  EXPECT_NE(outcome->closer->detail.find("too far"), std::string::npos) << outcome->closer->detail;
  EXPECT_LT((outcome->p_W - outcome->closer->p_W_before).norm(), 1e-9);
  EXPECT_LT((outcome->p_W - X_WO_ * target_O).norm(), 0.006);
}

// The simulated robot, except that its first `failures` grasps are reported as slipped (not
// held), as a gripper that closes on nothing would report them, and its grasp number `refused`
// (1-based; 0: none) is refused as out of reach; it records every grasp pose.
class SlippingRobot : public robot::Robot {
 public:
  SlippingRobot(robot::SimRobot& robot, int failures, int refused = 0)
      : robot_(robot), failures_(failures), refused_(refused) {}
  absl::StatusOr<robot::RobotStatus> Status() const override { return robot_.Status(); }
  geometry::PinholeCamera camera() const override { return robot_.camera(); }
  absl::Status MoveEndEffector(const RigidTransform& X_WE) override {
    return robot_.MoveEndEffector(X_WE);
  }
  absl::Status MoveCamera(const RigidTransform& X_WC) override { return robot_.MoveCamera(X_WC); }
  absl::StatusOr<robot::RgbdFrame> Capture() override {
    ++captures;
    return robot_.Capture();
  }
  absl::Status SetGripper(bool closed) override { return robot_.SetGripper(closed); }
  absl::StatusOr<robot::GraspOutcome> ExecuteGrasp(const RigidTransform& X_WG, double approach_m,
                                                   double opening_m) override {
    grasps.push_back(X_WG);
    if (static_cast<int>(grasps.size()) == refused_) {
      return absl::InvalidArgumentError("out of reach (test)");
    }
    auto outcome = robot_.ExecuteGrasp(X_WG, approach_m, opening_m);
    if (outcome.ok() && static_cast<int>(grasps.size()) <= failures_) {
      outcome->held = false;
      outcome->detail = "slipped (test)";
      if (push_on_slip_W.norm() > 0) {  // the slipping finger pushed the objects
        sim::SimWorld& world = robot_.world();
        const std::vector<sim::PlacedObject> placed = world.objects();
        world.ClearObjects();
        for (const sim::PlacedObject& object : placed) {
          RigidTransform X_WO = object.X_WO;
          X_WO.translation() += push_on_slip_W;
          DON_RETURN_IF_ERROR(world.AddObject(object.model, X_WO, object.deformation).status());
        }
        DON_RETURN_IF_ERROR(world.Commit());
      }
    }
    return outcome;
  }
  absl::Status SetHandEyeExtrinsics(const RigidTransform& X_EC) override {
    return robot_.SetHandEyeExtrinsics(X_EC);
  }
  void EStop() override { robot_.EStop(); }
  absl::Status Reset() override { return robot_.Reset(); }

  std::vector<RigidTransform> grasps;
  int captures = 0;
  /// Nonzero: each reported slip also moves every object by this much.
  Eigen::Vector3d push_on_slip_W = Eigen::Vector3d::Zero();

 private:
  robot::SimRobot& robot_;
  int failures_;
  int refused_;
};

// The retry tests' target, on the side the three front views see.
const Eigen::Vector3d kRetryTarget_O(-0.025, 0.0, 0.05);

double RotationDeg(const RigidTransform& a, const RigidTransform& b) {
  return Eigen::AngleAxisd(a.linear().transpose() * b.linear()).angle() * 180 / M_PI;
}

TEST_F(GraspPipelineTest, RetriesADistinctCandidateAfterAFailedHold) {
  const Eigen::Vector3d target_O = kRetryTarget_O;
  const GraspPipelineOptions options = RetryOptions(4);
  auto pipeline = GraspPipeline::Create(options);
  ASSERT_TRUE(pipeline.ok()) << pipeline.status();
  SlippingRobot robot(*robot_, /*failures=*/2);
  auto outcome = pipeline->Run(robot, GroundTruthMatcher(target_O));
  ASSERT_TRUE(outcome.ok()) << outcome.status();
  ASSERT_EQ(outcome->result, GraspPointResult::kMatchFound) << outcome->detail;
  ASSERT_GE(outcome->plan->feasible.size(), 3u);
  // Two reported slips, then the third grasp holds: no fourth.
  ASSERT_EQ(outcome->attempts.size(), 3u);
  ASSERT_EQ(robot.grasps.size(), 3u);
  EXPECT_EQ(outcome->attempts[0].candidate, 0);
  EXPECT_LT((outcome->attempts[0].X_WG.matrix() - outcome->plan->X_WG.matrix()).norm(), 1e-12);
  EXPECT_FALSE(outcome->attempts[0].grasp.held);
  EXPECT_FALSE(outcome->attempts[1].grasp.held);
  EXPECT_TRUE(outcome->attempts[2].grasp.held) << outcome->attempts[2].grasp.detail;
  for (int i = 0; i < 3; ++i) {
    const GraspAttempt& attempt = outcome->attempts[i];
    EXPECT_LT((attempt.X_WG.matrix() - robot.grasps[i].matrix()).norm(), 1e-12) << i;
    EXPECT_LT((attempt.X_WG.matrix() -
               outcome->plan->feasible[attempt.candidate].X_WG.matrix()).norm(), 1e-12)
        << i;
    // Each retry is the first candidate that differs enough from every pose tried before it.
    for (int j = 0; j < i; ++j) {
      const GraspAttempt& before = outcome->attempts[j];
      EXPECT_GT(attempt.candidate, before.candidate);
      EXPECT_TRUE((attempt.X_WG.translation() - before.X_WG.translation()).norm() >=
                      options.retry_min_distance_m ||
                  RotationDeg(attempt.X_WG, before.X_WG) >= options.retry_min_angle_deg)
          << i << " against " << j;
    }
  }
  for (int c = outcome->attempts[0].candidate + 1; c < outcome->attempts[1].candidate; ++c) {
    const RigidTransform& skipped = outcome->plan->feasible[c].X_WG;
    EXPECT_LT((skipped.translation() - outcome->attempts[0].X_WG.translation()).norm(),
              options.retry_min_distance_m)
        << c;
    EXPECT_LT(RotationDeg(skipped, outcome->attempts[0].X_WG), options.retry_min_angle_deg) << c;
  }
  // The outcome reports the grasp that held.
  EXPECT_TRUE(outcome->grasp.held);
  EXPECT_LT((outcome->X_WG.matrix() - outcome->attempts[2].X_WG.matrix()).norm(), 1e-12);
  EXPECT_NEAR(outcome->latency.execution_s,
              outcome->attempts[0].execution_s + outcome->attempts[1].execution_s +
                  outcome->attempts[2].execution_s,
              1e-9);
}

TEST_F(GraspPipelineTest, DoesNotRetryByDefaultAndStopsAtMaxAttempts) {
  const Eigen::Vector3d target_O = kRetryTarget_O;
  for (int max_attempts : {1, 2}) {
    const GraspPipelineOptions options = RetryOptions(max_attempts);
    auto pipeline = GraspPipeline::Create(options);
    ASSERT_TRUE(pipeline.ok()) << pipeline.status();
    SlippingRobot robot(*robot_, /*failures=*/100);
    auto outcome = pipeline->Run(robot, GroundTruthMatcher(target_O));
    ASSERT_TRUE(outcome.ok()) << outcome.status();
    ASSERT_EQ(outcome->result, GraspPointResult::kMatchFound) << outcome->detail;
    EXPECT_EQ(outcome->attempts.size(), static_cast<size_t>(max_attempts));
    EXPECT_EQ(robot.grasps.size(), static_cast<size_t>(max_attempts));
    EXPECT_TRUE(outcome->executed);
    EXPECT_FALSE(outcome->grasp.held);
    EXPECT_EQ(outcome->grasp.detail, "slipped (test)");
  }
}

TEST_F(GraspPipelineTest, ARetryTheRobotRefusesCountsAsFailedButTheFirstGraspsErrorIsReturned) {
  const Eigen::Vector3d target_O = kRetryTarget_O;
  const GraspPipelineOptions options = RetryOptions(3);
  auto pipeline = GraspPipeline::Create(options);
  ASSERT_TRUE(pipeline.ok()) << pipeline.status();
  {
    SlippingRobot robot(*robot_, /*failures=*/1, /*refused=*/2);
    auto outcome = pipeline->Run(robot, GroundTruthMatcher(target_O));
    ASSERT_TRUE(outcome.ok()) << outcome.status();
    ASSERT_EQ(outcome->result, GraspPointResult::kMatchFound) << outcome->detail;
    ASSERT_EQ(outcome->attempts.size(), 3u);
    EXPECT_FALSE(outcome->attempts[1].grasp.held);
    EXPECT_EQ(outcome->attempts[1].grasp.detail, "not executed: out of reach (test)");
    EXPECT_TRUE(outcome->attempts[2].grasp.held) << outcome->attempts[2].grasp.detail;
    EXPECT_TRUE(outcome->grasp.held);
  }
  {
    SlippingRobot robot(*robot_, /*failures=*/0, /*refused=*/1);
    auto outcome = pipeline->Run(robot, GroundTruthMatcher(target_O));
    EXPECT_EQ(outcome.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_EQ(robot.grasps.size(), 1u);
  }
}

// A slip that pushes the object 6 cm (more than its 2.5 cm radius): the retry on the first plan
// closes on the empty place the object left; with retry_rescan, the robot searches again and
// grasps the target where the object now is.
TEST_F(GraspPipelineTest, ARescanRetryFollowsAnObjectTheFailedGraspMoved) {
  const Eigen::Vector3d target_O = kRetryTarget_O;
  const Eigen::Vector3d push_W(0, 0.06, 0);
  for (const bool rescan : {false, true}) {
    SCOPED_TRACE(rescan ? "retry_rescan" : "the first plan");
    if (rescan) SetUp();  // the object back where it started
    GraspPipelineOptions options = RetryOptions(2);
    options.retry_rescan = rescan;
    auto pipeline = GraspPipeline::Create(options);
    ASSERT_TRUE(pipeline.ok()) << pipeline.status();
    SlippingRobot robot(*robot_, /*failures=*/1);
    robot.push_on_slip_W = push_W;
    auto outcome = pipeline->Run(robot, GroundTruthMatcher(target_O));
    ASSERT_TRUE(outcome.ok()) << outcome.status();
    ASSERT_EQ(outcome->result, GraspPointResult::kMatchFound) << outcome->detail;
    ASSERT_EQ(outcome->attempts.size(), 2u) << outcome->retry_detail;
    const size_t views = options.viewpoints_X_WC.size();
    const Eigen::Vector3d first_target_W = X_WO_ * target_O;
    const Eigen::Vector3d pushed_target_W = first_target_W + push_W;
    // The outcome's point and plan are the first search's.
    EXPECT_LT((outcome->p_W - first_target_W).norm(), 0.006);
    EXPECT_EQ(outcome->attempts[0].scan, 0);
    EXPECT_LT((outcome->attempts[0].p_W - first_target_W).norm(), 0.006);
    const GraspAttempt& retry = outcome->attempts[1];
    if (!rescan) {
      EXPECT_EQ(robot.captures, static_cast<int>(views));
      EXPECT_EQ(outcome->rescans, 0);
      EXPECT_EQ(retry.scan, 0);
      EXPECT_GT(retry.candidate, 0);
      EXPECT_FALSE(retry.grasp.held) << "the first plan's retry grasps where the object was";
      EXPECT_DOUBLE_EQ(outcome->latency.rescan_s, 0);
    } else {
      EXPECT_EQ(robot.captures, static_cast<int>(2 * views));
      EXPECT_EQ(outcome->rescans, 1);
      EXPECT_EQ(retry.scan, 1);
      EXPECT_LT((retry.p_W - pushed_target_W).norm(), 0.006) << FormatVector(retry.p_W);
      EXPECT_TRUE(retry.grasp.held) << retry.grasp.detail;
      EXPECT_LT((retry.X_WG.translation() - pushed_target_W).norm(), 0.03);
      EXPECT_GT(outcome->latency.rescan_s, 0);
      EXPECT_TRUE(outcome->grasp.held);
    }
  }
}

// A rescan that no longer finds the target (it was pushed out of every view) stops retrying
// and says why.
TEST_F(GraspPipelineTest, ARescanThatFindsNoMatchStopsRetrying) {
  GraspPipelineOptions options = RetryOptions(3);
  options.retry_rescan = true;
  auto pipeline = GraspPipeline::Create(options);
  ASSERT_TRUE(pipeline.ok()) << pipeline.status();
  SlippingRobot robot(*robot_, /*failures=*/100);
  robot.push_on_slip_W = Eigen::Vector3d(0, 0.6, 0);
  auto outcome = pipeline->Run(robot, GroundTruthMatcher(kRetryTarget_O));
  ASSERT_TRUE(outcome.ok()) << outcome.status();
  ASSERT_EQ(outcome->result, GraspPointResult::kMatchFound) << outcome->detail;
  EXPECT_EQ(outcome->attempts.size(), 1u);
  EXPECT_EQ(outcome->rescans, 1);
  EXPECT_FALSE(outcome->grasp.held);
  EXPECT_THAT(outcome->retry_detail, ::testing::HasSubstr("rescan 1: NO_MATCH"));
}

TEST(NextRetryCandidateTest, SkipsTriedAndNearbyPoses) {
  GraspPlan plan;
  const auto pose = [](double x_m, double yaw_deg) {
    RigidTransform X = RigidTransform::Identity();
    X.translation() = Eigen::Vector3d(x_m, 0, 0);
    X.linear() = Eigen::AngleAxisd(yaw_deg * M_PI / 180, Eigen::Vector3d::UnitZ()).matrix();
    return X;
  };
  // 0 tried; 1 is 3 mm and 10 deg from it (too close); 2 is 3 mm and 30 deg (rotated enough);
  // 3 is 8 mm and 0 deg (moved enough).
  for (const RigidTransform& X : {pose(0, 0), pose(0.003, 10), pose(0.003, 30), pose(0.008, 0)}) {
    plan.feasible.emplace_back();
    plan.feasible.back().X_WG = X;
  }
  std::vector<GraspAttempt> attempts(1);
  attempts[0].candidate = 0;
  attempts[0].X_WG = plan.feasible[0].X_WG;
  EXPECT_EQ(NextRetryCandidate(plan, attempts, 0.005, 20), 2);
  attempts.emplace_back();
  attempts.back().candidate = 2;
  attempts.back().X_WG = plan.feasible[2].X_WG;
  EXPECT_EQ(NextRetryCandidate(plan, attempts, 0.005, 20), 3);
  // With no separation required, the next untried candidate.
  EXPECT_EQ(NextRetryCandidate(plan, attempts, 0, 0), 1);
  attempts.emplace_back();
  attempts.back().candidate = 3;
  attempts.back().X_WG = plan.feasible[3].X_WG;
  EXPECT_EQ(NextRetryCandidate(plan, attempts, 0.005, 20), -1);
  // For another search's plan (retry_rescan), indices of this one's attempts do not count as
  // tried, only their poses: with no separation, candidate 0 of the new plan.
  EXPECT_EQ(NextRetryCandidate(plan, attempts, 0, 0, /*scan=*/1), 0);
  EXPECT_EQ(NextRetryCandidate(plan, attempts, 0.005, 20, /*scan=*/1), -1);
}

TEST(GraspPipelineCreateTest, ValidatesOptions) {
  GraspPipelineOptions options;
  options.match_threshold = 1;
  EXPECT_EQ(GraspPipeline::Create(options).status().code(), absl::StatusCode::kInvalidArgument);
  options.viewpoints_X_WC = {RigidTransform::Identity()};
  options.match_threshold = 0;
  EXPECT_EQ(GraspPipeline::Create(options).status().code(), absl::StatusCode::kInvalidArgument);
  options.match_threshold = 1;
  options.look_closer.enabled = true;
  EXPECT_TRUE(GraspPipeline::Create(options).ok());
  options.look_closer.search_radius_m = 0;
  const auto bad = GraspPipeline::Create(options);
  EXPECT_EQ(bad.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(bad.status().message().find("search_radius_m"), std::string::npos) << bad.status();
  options.look_closer = LookCloserOptions();
  for (int max_attempts : {0, 21}) {
    options.max_attempts = max_attempts;
    const auto bad_attempts = GraspPipeline::Create(options);
    EXPECT_EQ(bad_attempts.status().code(), absl::StatusCode::kInvalidArgument) << max_attempts;
    EXPECT_NE(bad_attempts.status().message().find("max_attempts"), std::string::npos);
  }
  options.max_attempts = 3;
  options.retry_min_distance_m = -0.001;
  EXPECT_EQ(GraspPipeline::Create(options).status().code(), absl::StatusCode::kInvalidArgument);
  options.retry_min_distance_m = 0.005;
  options.retry_min_angle_deg = std::nan("");
  EXPECT_EQ(GraspPipeline::Create(options).status().code(), absl::StatusCode::kInvalidArgument);
  options.retry_min_angle_deg = 20;
  EXPECT_TRUE(GraspPipeline::Create(options).ok());
}

}  // namespace
}  // namespace don::grasp
