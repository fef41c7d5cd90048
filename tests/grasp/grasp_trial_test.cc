// The grasp-trial module every trial runner shares: scoring (grasp_trial.h), the viewpoint
// ring (viewpoint_ring.h), the option table's ranges (pipeline_option_table.h) and the
// simulated arrangement (sim_trial.h).

#include "core/grasp/grasp_trial.h"

#include <cmath>

#include "core/grasp/pipeline_option_table.h"
#include "core/sim_robot/sim_trial.h"
#include "core/grasp/viewpoint_ring.h"
#include "core/sim/world.h"
#include "gtest/gtest.h"
#include "tests/common/test_meshes.h"

namespace don::grasp {
namespace {

using geometry::RigidTransform;

// Fingers close along y_G = W's y: contacts at y = +-0.02 around the midpoint (0.5, 0, 0.1).
struct HeldGrasp {
  RigidTransform X_WG = RigidTransform::Identity();
  robot::GraspOutcome grasp;
  HeldGrasp() {
    grasp.contact = true;
    grasp.held = true;
    grasp.object_name = "mug";
    grasp.contact_midpoint_W = Eigen::Vector3d(0.5, 0.0, 0.1);
    grasp.width_m = 0.04;
  }
};

TEST(ScoreAttemptTest, MeasuresTheTruePointAgainstTheFingerContactSegment) {
  const HeldGrasp held;
  // 1.5 cm along the segment and 1 cm above it: 1 cm from the segment, within 20 mm but not
  // within 10 mm (1 cm exactly is within).
  TrialTruth truth{true, "mug", Eigen::Vector3d(0.5, 0.015, 0.11)};
  AttemptScore score = ScoreAttempt(truth, held.X_WG, held.grasp);
  ASSERT_TRUE(score.grasp_error_m.has_value());
  EXPECT_NEAR(*score.grasp_error_m, 0.01, 1e-12);
  EXPECT_NEAR(*score.finger_error_m, std::hypot(0.005, 0.01), 1e-12);
  EXPECT_TRUE(score.right_object);
  EXPECT_TRUE(score.success);
  truth.p_W_true.z() = 0.115;  // 1.5 cm from the segment
  score = ScoreAttempt(truth, held.X_WG, held.grasp);
  EXPECT_TRUE(score.success);
  EXPECT_FALSE(score.tight_success);
  // 3 cm beyond the segment's end (y = 0.05): 3 cm from the nearer contact.
  truth.p_W_true = Eigen::Vector3d(0.5, 0.05, 0.1);
  score = ScoreAttempt(truth, held.X_WG, held.grasp);
  EXPECT_NEAR(*score.grasp_error_m, 0.03, 1e-12);
  EXPECT_FALSE(score.success);
}

TEST(ScoreAttemptTest, AGraspOfAnotherObjectOrNotHeldFails) {
  HeldGrasp held;
  const TrialTruth truth{true, "mug", Eigen::Vector3d(0.5, 0.0, 0.1)};
  held.grasp.object_name = "cup";
  AttemptScore score = ScoreAttempt(truth, held.X_WG, held.grasp);
  EXPECT_NEAR(*score.grasp_error_m, 0.0, 1e-12);
  EXPECT_FALSE(score.right_object);
  EXPECT_FALSE(score.success);
  held.grasp.object_name = "mug";
  held.grasp.held = false;
  EXPECT_FALSE(ScoreAttempt(truth, held.X_WG, held.grasp).success);
  held.grasp.contact = false;
  EXPECT_FALSE(ScoreAttempt(truth, held.X_WG, held.grasp).grasp_error_m.has_value());
}

TEST(ScoreTrialTest, ScoresLocatedPointsGraspsAndAbsentTrials) {
  const HeldGrasp held;
  const TrialTruth truth{true, "mug", Eigen::Vector3d(0.5, 0.0, 0.1)};
  GraspPointOutcome outcome;
  outcome.result = GraspPointResult::kNoGrasp;
  outcome.p_W = Eigen::Vector3d(0.5, 0.0, 0.13);
  TrialScore score = ScoreTrial(truth, outcome);
  EXPECT_TRUE(score.located);
  EXPECT_NEAR(*score.point_error_m, 0.03, 1e-12);
  EXPECT_FALSE(score.final_attempt.has_value());
  EXPECT_FALSE(score.success);

  // Executed: a first attempt that slipped, then one on another object that held.
  outcome.result = GraspPointResult::kMatchFound;
  outcome.executed = true;
  GraspAttempt slipped;
  slipped.X_WG = held.X_WG;
  slipped.grasp = held.grasp;
  slipped.grasp.held = false;
  GraspAttempt wrong = slipped;
  wrong.grasp = held.grasp;
  wrong.grasp.object_name = "cup";
  outcome.attempts = {slipped, wrong};
  outcome.X_WG = wrong.X_WG;
  outcome.grasp = wrong.grasp;
  score = ScoreTrial(truth, outcome);
  EXPECT_FALSE(score.success);
  EXPECT_FALSE(score.first_attempt_success);
  EXPECT_TRUE(score.wrong_object);
  outcome.attempts.back().grasp.object_name = outcome.grasp.object_name = "mug";
  score = ScoreTrial(truth, outcome);
  EXPECT_TRUE(score.success);
  EXPECT_TRUE(score.tight_success);
  EXPECT_FALSE(score.wrong_object);

  // Absent target: right when NO_MATCH, and nothing else is scored.
  const TrialTruth absent{false, "", Eigen::Vector3d::Zero()};
  EXPECT_FALSE(ScoreTrial(absent, outcome).no_match_correct);
  outcome = GraspPointOutcome();
  score = ScoreTrial(absent, outcome);
  EXPECT_TRUE(score.no_match_correct);
  EXPECT_FALSE(score.present);
  EXPECT_FALSE(score.point_error_m.has_value());
}

TEST(ViewpointRingTest, LooksAtTheCentreFromEvenlySpacedAzimuths) {
  ViewpointRingOptions options;
  options.count = 3;
  const auto views = ViewpointRing(options);
  ASSERT_TRUE(views.ok()) << views.status();
  ASSERT_EQ(views->size(), 3u);
  const Eigen::Vector3d look_at = options.target_W + Eigen::Vector3d(0, 0, options.look_height_m);
  for (int i = 0; i < 3; ++i) {
    const RigidTransform& X_WC = (*views)[i];
    const Eigen::Vector3d offset = X_WC.translation() - look_at;
    EXPECT_NEAR(offset.norm(), 0.55, 1e-9);
    EXPECT_NEAR(offset.z(), 0.55 * std::sin(0.9), 1e-9);
    EXPECT_NEAR(std::atan2(offset.y(), offset.x()),
                std::remainder(M_PI + 2 * M_PI * i / 3, 2 * M_PI), 1e-9);
    // The camera's +z (optical axis) points at the centre.
    EXPECT_NEAR(X_WC.linear().col(2).dot(-offset.normalized()), 1.0, 1e-9);
  }
  EXPECT_LT((*views)[0].translation().x(), look_at.x());  // the first from the robot's side
  for (int count : {0, 17}) {
    options.count = count;
    const auto bad = ViewpointRing(options);
    EXPECT_EQ(bad.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_NE(bad.status().message().find("viewpoint_count is " + std::to_string(count)),
              std::string::npos)
        << bad.status();
  }
}

TEST(PipelineOptionTableTest, DefaultsAreInRangeAndErrorsNameTheField) {
  GraspPipelineOptions options;
  EXPECT_TRUE(CheckPipelineOptionRanges(options).ok()) << CheckPipelineOptionRanges(options);
  for (const PipelineOption& option : PipelineOptionTable()) {
    GraspPipelineOptions changed;
    option.set(changed, option.max);
    EXPECT_EQ(option.get(changed), option.max) << option.field;
    EXPECT_TRUE(CheckPipelineOptionRanges(changed).ok()) << option.field;
    if (option.kind == PipelineOption::Kind::kBool) continue;
    option.set(changed, option.max + 1);
    const absl::Status bad = CheckPipelineOptionRanges(changed);
    EXPECT_EQ(bad.code(), absl::StatusCode::kInvalidArgument) << option.field;
    EXPECT_EQ(bad.message().rfind(option.field + " is ", 0), 0u) << bad;
  }
  options.viewpoints_X_WC = {RigidTransform::Identity()};
  options.match_threshold = 1;
  options.planner.contact_depths_m = {0.05};
  EXPECT_NE(ValidateGraspPipelineOptions(options).message().find("planner.contact_depths_m"),
            std::string::npos);
}

class SimTrialTest : public ::testing::Test {
 protected:
  void SetUp() override {
    robot::SimRobotOptions options;
    options.camera = geometry::PinholeCamera::Carmine().Scaled(0.25);
    robot_ = robot::SimRobot::Create(sim::SimWorld::Create().value(), options).value();
    setup_.target = TrialObject{don::testing::MakeCylinder(), Eigen::Vector3f(0.02, 0, 0.03)};
    setup_.deformation = 0.5;
    setup_.seed = 7;
  }
  std::unique_ptr<robot::SimRobot> robot_;
  TrialSetup setup_;
};

TEST_F(SimTrialTest, ArrangementDependsOnTheSeedAlone) {
  const auto first = ArrangeTrial(*robot_, setup_);
  ASSERT_TRUE(first.ok()) << first.status();
  EXPECT_TRUE(first->truth.present);
  EXPECT_EQ(first->truth.object_name, "test_cylinder");
  EXPECT_EQ(first->description.rfind("test_cylinder (", 0), 0u) << first->description;
  ASSERT_EQ(robot_->world().objects().size(), 1u);
  EXPECT_EQ(first->target_instance, robot_->world().objects()[0].instance_id);
  const auto capture = robot_->Capture();
  ASSERT_TRUE(capture.ok());
  // Another seed, then this one again: the same arrangement and the same sensor noise.
  setup_.seed = 8;
  const auto other = ArrangeTrial(*robot_, setup_);
  ASSERT_TRUE(other.ok());
  EXPECT_GT((other->truth.p_W_true - first->truth.p_W_true).norm(), 1e-6);
  setup_.seed = 7;
  const auto again = ArrangeTrial(*robot_, setup_);
  ASSERT_TRUE(again.ok());
  EXPECT_EQ(again->truth.p_W_true, first->truth.p_W_true);
  EXPECT_EQ(again->description, first->description);
  const auto recaptured = robot_->Capture();
  ASSERT_TRUE(recaptured.ok());
  EXPECT_EQ(cv::norm(capture->depth_mm, recaptured->depth_mm, cv::NORM_INF), 0.0);
}

TEST_F(SimTrialTest, AbsentTrialsClearTheTableAndSetupsAreValidated) {
  setup_.target.reset();
  const auto absent = ArrangeTrial(*robot_, setup_);
  ASSERT_TRUE(absent.ok()) << absent.status();
  EXPECT_FALSE(absent->truth.present);
  EXPECT_TRUE(robot_->world().objects().empty());
  setup_.deformation = 1.5;
  EXPECT_EQ(ValidateTrialSetup(setup_).message(), "deformation is 1.5; it must be in [0, 1]");
  setup_.deformation = 0.5;
  setup_.target = TrialObject{don::testing::MakeCylinder(), Eigen::Vector3f::Zero()};
  setup_.distractors = {don::testing::MakeCylinder()};
  const auto twice = ArrangeTrial(*robot_, setup_);
  EXPECT_EQ(twice.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(twice.status().message().find("distractors"), std::string::npos);
}

}  // namespace
}  // namespace don::grasp
