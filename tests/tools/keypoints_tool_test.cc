// Runs the real `don` executable on the cross-instance keypoint flags: `don keypoints`,
// `don evaluate --keypoints` and `don grasp --reference-keypoint / --trial-objects`.

#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <cstdio>
#include <filesystem>
#include <string>

#include "core/scene/scene_log.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/tools/run_don.h"

namespace {
namespace fs = std::filesystem;
using ::testing::HasSubstr;

using Result = don::testing::DonResult;
using don::testing::RunDon;

class KeypointsToolTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    root_ = new fs::path(fs::temp_directory_path() /
                         ("don_keypoints_tool_" + std::to_string(getpid())));
    fs::remove_all(*root_);
    for (const char* name : {"sneakers", "bootie"}) {
      const Result r = RunDon("collect --out " + (*root_ / name).string() + " --objects " + name +
                              " --scenes 1 --duration-s 1.5 --seed 5");
      ASSERT_EQ(r.exit_code, 0) << r.output;
    }
  }
  static void TearDownTestSuite() {
    fs::remove_all(*root_);
    delete root_;
  }
  static std::string Scene(const char* name) { return (*root_ / name / "scene_000").string(); }
  static int FirstFrame(const char* name) {
    return don::scene::SceneLog::Open(Scene(name)).value().FrameIndices().front();
  }
  static fs::path* root_;
};
fs::path* KeypointsToolTest::root_ = nullptr;

TEST_F(KeypointsToolTest, DrawsTheKeypointSheets) {
  const fs::path out = *root_ / "sheets";
  const Result r = RunDon("keypoints --objects sneakers,mug --out " + out.string());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_THAT(r.output, HasSubstr("heel"));
  EXPECT_THAT(r.output, HasSubstr("handle"));
  EXPECT_TRUE(fs::exists(out / "sneakers.png"));
  EXPECT_TRUE(fs::exists(out / "mug.png"));
  EXPECT_EQ(RunDon("keypoints").exit_code, 2);  // --out is required
}

TEST_F(KeypointsToolTest, EvaluatesCrossInstanceKeypointsWithTheTrivialGuesses) {
  const Result r = RunDon("evaluate --keypoints --scenes " + Scene("sneakers") + "," +
                          Scene("bootie") + " --pairs 4 --json " +
                          (*root_ / "report.json").string());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_THAT(r.output, HasSubstr("RESULT category=shoe pairs=4"));
  EXPECT_THAT(r.output, HasSubstr("baseline_mask_centre_median_px="));
  EXPECT_THAT(r.output, HasSubstr("baseline_same_pixel_pck20="));
  EXPECT_TRUE(fs::exists(*root_ / "report.json"));
}

TEST_F(KeypointsToolTest, KeypointFlagsGiveClearErrors) {
  // One instance only: nothing to pair across instances.
  Result r = RunDon("evaluate --keypoints --scenes " + Scene("sneakers"));
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_THAT(r.output, HasSubstr("two different instances"));
  r = RunDon("evaluate --scenes " + Scene("sneakers") + " --category shoe");
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_THAT(r.output, HasSubstr("--category needs --keypoints"));
  r = RunDon("evaluate --keypoints --scenes " + Scene("sneakers") + " --queries 3");
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_THAT(r.output, HasSubstr("--queries does not apply to --keypoints"));

  // An unknown keypoint name is named, with the valid ones.
  const std::string grasp = "grasp --model /nonexistent/model.pt --reference-scene " +
                            Scene("sneakers") + " --reference-frame " +
                            std::to_string(FirstFrame("sneakers"));
  r = RunDon(grasp + " --reference-keypoint nose");
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_THAT(r.output, HasSubstr("'nose'"));
  EXPECT_THAT(r.output, HasSubstr("heel, toe, opening_back"));
  r = RunDon(grasp + " --pixel 10,10 --trial-objects bootie");
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_THAT(r.output, HasSubstr("--trial-objects needs --reference-keypoint"));
  r = RunDon(grasp + " --pixel 10,10 --reference-keypoint heel");
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_THAT(r.output, HasSubstr("either --pixel or --reference-keypoint"));
}

}  // namespace
