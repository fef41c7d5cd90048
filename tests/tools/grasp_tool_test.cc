// `don grasp --help`: every flag, with its default, on stdout, exit 0 (issue 27).

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/tools/run_don.h"

namespace don::testing {
namespace {

using ::testing::HasSubstr;

TEST(GraspToolTest, HelpListsEveryFlagWithItsDefaultOnStdout) {
  // stdout only: the command's stderr goes to /dev/null (RunDon appends its own 2>&1).
  const DonResult r = RunDon("grasp --help 2>/dev/null; exit $?");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  for (const char* flag : {"model",
                           "reference-scene",
                           "reference-frame",
                           "pixel",
                           "trials",
                           "deformation",
                           "seed",
                           "out",
                           "threshold",
                           "distractors",
                           "max-samples",
                           "max-unobserved-fraction",
                           "min-pad-support-mm",
                           "max-pad-normal-deg",
                           "pad-compliance-mm",
                           "views",
                           "collision-margin-mm",
                           "contact-margin-mm",
                           "absent-trials",
                           "min-views",
                           "max-antipodal-deg",
                           "antipodal-scale-deg",
                           "reference-keypoint",
                           "trial-objects",
                           "finger-pad-mm",
                           "axis-directions",
                           "contact-depths-mm",
                           "axis-depths-mm",
                           "max-reprojection-px",
                           "search-min-height-mm",
                           "sample-radius-mm",
                           "normal-radius-mm",
                           "smooth-radius-mm",
                           "min-width-mm",
                           "wall-thickness-mm",
                           "wall-pinch-cost",
                           "pre-grasp-clearance-mm",
                           "vote",
                           "look-closer",
                           "look-closer-distance-mm",
                           "look-closer-radius-mm",
                           "look-closer-min-elevation-deg",
                           "look-closer-fuse",
                           "look-closer-mode",
                           "look-closer-max-move-mm",
                           "target-distance-scale-mm",
                           "approach-weight",
                           "oracle-matches",
                           "crop-cloud",
                           "planner-threads",
                           "max-attempts",
                           "retry-min-distance-mm",
                           "retry-min-angle-deg",
                           "retry-rescan",
                           "vote-candidates",
                           "vote-radius-px",
                           "vote-skip-back-faces",
                           "vote-mean-score",
                           "camera-scale"}) {
    EXPECT_THAT(r.output, HasSubstr(std::string("\n  --") + flag + " ")) << flag;
  }
  // Defaults in the flag's unit, from core's options.
  EXPECT_THAT(r.output, HasSubstr("[planner.sample_radius_m] (default: 35)"));
  EXPECT_THAT(r.output, HasSubstr("[look_closer.distance_m] (default: 400)"));
  EXPECT_THAT(r.output, HasSubstr("(default: 1.5x the model's calibrated)"));
  EXPECT_THAT(r.output, HasSubstr("--axis-depths-mm A,B"));
  EXPECT_THAT(r.output, HasSubstr("(default: 4,8,12)"));
}

TEST(GraspToolTest, MillimetreListsMustBeLengths) {
  for (const char* flag : {"--axis-depths-mm 4,x", "--contact-depths-mm -1", "--axis-depths-mm nan"}) {
    const DonResult r = RunDon(std::string("grasp --model m.pt --reference-scene s --pixel 1,1 ") + flag);
    EXPECT_NE(r.exit_code, 0) << flag;
    EXPECT_THAT(r.output, HasSubstr("is not a length in mm")) << flag << ": " << r.output;
  }
}

TEST(GraspToolTest, UnknownFlagsAreNamed) {
  const DonResult r = RunDon("grasp --sample-radius 5");
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_THAT(r.output, HasSubstr("unknown flag --sample-radius"));
}

}  // namespace
}  // namespace don::testing
