#include "core/eval/keypoint_eval.h"

#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <random>

#include "core/sim_robot/collect.h"
#include "core/sim_robot/sim_robot.h"
#include "core/scene/scene_log.h"
#include "core/sim/object_library.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace don::eval {
namespace {
namespace fs = std::filesystem;
using ::testing::HasSubstr;

TEST(KeypointEvalTest, QueriesPairSameNamedKeypointsVisibleInBothFrames) {
  const std::vector<VisibleKeypoint> a = {{"heel", {10, 20}}, {"toe", {30, 40}}, {"tongue", {1, 2}}};
  const std::vector<VisibleKeypoint> b = {{"toe", {33, 44}}, {"heel", {12, 18}}};
  const auto queries = CrossInstanceQueries(a, b);
  ASSERT_EQ(queries.size(), 2u);  // the tongue is hidden in B
  EXPECT_EQ(queries[0].keypoint, "heel");
  EXPECT_EQ(queries[0].a, cv::Point2d(10, 20));
  EXPECT_EQ(queries[0].b_true, cv::Point2d(12, 18));
  EXPECT_EQ(queries[1].keypoint, "toe");
  EXPECT_EQ(queries[1].b_true, cv::Point2d(33, 44));
  EXPECT_TRUE(CrossInstanceQueries(a, {}).empty());
}

TEST(KeypointEvalTest, MetricsOnAKnownCase) {
  // Frame B: the target instance 3 fills columns 50..99; instance 4 is elsewhere.
  cv::Mat instance(100, 100, CV_16UC1, cv::Scalar(4));
  instance.colRange(50, 100).setTo(3);
  KeypointMethodResult result;
  result.method = "m";
  // Heel truth (60, 50): answers 3-4-5 away (on target), 15 px away (on target) and 30 px
  // away at (30, 50) (on the other object). Toe truth (80, 10): exact, and 50 px off at (30, 10).
  const KeypointQuery heel{"heel", {0, 0}, {60, 50}}, toe{"toe", {0, 0}, {80, 10}};
  ScoreKeypointQuery(heel, {63, 54}, instance, 3, &result);
  ScoreKeypointQuery(heel, {75, 50}, instance, 3, &result);
  ScoreKeypointQuery(heel, {30, 50}, instance, 3, &result);
  ScoreKeypointQuery(toe, {80, 10}, instance, 3, &result);
  ScoreKeypointQuery(toe, {30, 10}, instance, 3, &result);
  const MethodResult all = result.Summary();
  EXPECT_DOUBLE_EQ(all.Median(), 15);
  EXPECT_DOUBLE_EQ(all.Mean(), (5 + 15 + 30 + 0 + 50) / 5.0);
  EXPECT_DOUBLE_EQ(all.Pck(10), 2 / 5.0);
  EXPECT_DOUBLE_EQ(all.Pck(20), 3 / 5.0);
  EXPECT_DOUBLE_EQ(all.Pck(40), 4 / 5.0);
  EXPECT_DOUBLE_EQ(result.OffTargetFraction(), 2 / 5.0);
  const MethodResult heels = result.Summary("heel");
  ASSERT_EQ(heels.errors_px.size(), 3u);
  EXPECT_DOUBLE_EQ(heels.Median(), 15);
  EXPECT_DOUBLE_EQ(heels.Pck(10), 1 / 3.0);
  EXPECT_DOUBLE_EQ(result.OffTargetFraction("heel"), 1 / 3.0);
  EXPECT_DOUBLE_EQ(result.Summary("toe").Mean(), 25);
  EXPECT_TRUE(std::isnan(result.OffTargetFraction("tongue")));

  KeypointEvalReport report;
  report.category = "shoe";
  report.pairs = 2;
  report.queries = 5;
  report.keypoint_names = {"heel", "toe"};
  report.methods = {result};
  const std::string line = report.ResultLine();
  EXPECT_THAT(line, HasSubstr("RESULT category=shoe pairs=2 queries=5"));
  EXPECT_THAT(line, HasSubstr("m_median_px=15.00"));
  EXPECT_THAT(line, HasSubstr("m_pck20=0.600"));
  const std::string json = report.Json();
  EXPECT_THAT(json, HasSubstr("\"per_keypoint\": {\"heel\": {\"queries\": 3, \"median_px\": "
                              "15.0000"));
  EXPECT_THAT(report.Table(), HasSubstr("heel"));
}

bool PackagesInstalled() {
  const sim::ObjectLibraryOptions defaults;
  return fs::is_directory(defaults.sweethome3d_dir);
}

// Two small simulated scenes (sneakers, bootie) at 160x120, with ground truth.
class KeypointEvalScenesTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    if (!PackagesInstalled()) return;
    root_ = new fs::path(fs::temp_directory_path() /
                         ("keypoint_eval_" + std::to_string(getpid())));
    fs::remove_all(*root_);
    auto library = sim::ObjectLibrary::Create().value();
    robot::SimRobotOptions options;
    options.camera = geometry::PinholeCamera::Carmine().Scaled(0.25);
    auto robot = robot::SimRobot::Create(sim::SimWorld::Create().value(), options).value();
    std::mt19937 rng(4);
    for (const std::string& name : {"sneakers", "bootie"}) {
      auto log = scene::SceneLog::Create(*root_ / name, robot->camera()).value();
      robot::CollectSceneOptions collect;
      collect.duration_s = 3;
      collect.deformation = 0.3;
      auto collected =
          robot::CollectScene(*robot, {library.Load(name).value()}, collect, &rng, &log, nullptr);
      ASSERT_TRUE(collected.ok()) << collected.status();
    }
  }
  static void TearDownTestSuite() {
    if (root_) fs::remove_all(*root_);
    delete root_;
    root_ = nullptr;
  }
  void SetUp() override {
    if (!PackagesInstalled()) GTEST_SKIP() << "install sweethome3d-furniture";
  }
  static fs::path* root_;
};
fs::path* KeypointEvalScenesTest::root_ = nullptr;

TEST_F(KeypointEvalScenesTest, PairsDifferentInstancesAndScoresTheTrivialGuesses) {
  KeypointEvalOptions options;
  options.pairs = 12;
  auto report = EvaluateKeypoints({}, {*root_ / "sneakers", *root_ / "bootie"}, options);
  ASSERT_TRUE(report.ok()) << report.status();
  EXPECT_EQ(report->category, "shoe");
  EXPECT_EQ(report->pairs, 12);
  EXPECT_GE(report->queries, 12);
  for (const auto& [objects, count] : report->pairs_by_objects) {
    EXPECT_TRUE(objects == "sneakers->bootie" || objects == "bootie->sneakers") << objects;
  }
  EXPECT_THAT(report->keypoint_names, ::testing::Contains("heel"));
  ASSERT_EQ(report->methods.size(), 2u);
  EXPECT_EQ(report->methods[0].method, "baseline mask centre");
  EXPECT_EQ(report->methods[1].method, "baseline same pixel");
  for (const auto& m : report->methods) {
    ASSERT_EQ(static_cast<int>(m.errors_px.size()), report->queries);
  }
  // The mask centre of a shoe lies on the shoe (or close to it) and is never farther from a
  // keypoint of it than the shoe's extent in the image (160x120: under 120 px).
  EXPECT_LT(report->methods[0].Summary().Median(), 100);

  // Only the bootie as target: every pair goes sneakers -> bootie.
  options.target_objects = {"bootie"};
  report = EvaluateKeypoints({}, {*root_ / "sneakers", *root_ / "bootie"}, options);
  ASSERT_TRUE(report.ok()) << report.status();
  ASSERT_EQ(report->pairs_by_objects.size(), 1u);
  EXPECT_EQ(report->pairs_by_objects.begin()->first, "sneakers->bootie");
}

TEST_F(KeypointEvalScenesTest, OneInstanceOrAnUnknownTargetIsAnError) {
  KeypointEvalOptions options;
  auto report = EvaluateKeypoints({}, {*root_ / "sneakers"}, options);
  ASSERT_EQ(report.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(report.status().message(), HasSubstr("two different instances"));
  EXPECT_THAT(report.status().message(), HasSubstr("sneakers"));
  options.target_objects = {"mocassin"};
  report = EvaluateKeypoints({}, {*root_ / "sneakers", *root_ / "bootie"}, options);
  ASSERT_EQ(report.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(report.status().message(), HasSubstr("mocassin"));
  options.target_objects.clear();
  options.category = "mug";
  report = EvaluateKeypoints({}, {*root_ / "sneakers", *root_ / "bootie"}, options);
  ASSERT_EQ(report.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(report.status().message(), HasSubstr("'mug'"));
}

}  // namespace
}  // namespace don::eval
