// `don grasp --help`: every flag, with its default, on stdout, exit 0 (issue 27); its flags'
// errors; --pipeline-config and --print-pipeline-config.

#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <string>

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
                           "line-normal-radius-mm",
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
                           "camera-scale",
                           "pipeline-config",
                           "print-pipeline-config"}) {
    EXPECT_THAT(r.output, HasSubstr(std::string("\n  --") + flag + " ")) << flag;
  }
  // Defaults in the flag's unit, from core's options.
  EXPECT_THAT(r.output, HasSubstr("[planner.sample_radius_m] (default: 35)"));
  EXPECT_THAT(r.output, HasSubstr("[look_closer.distance_m] (default: 400)"));
  EXPECT_THAT(r.output, HasSubstr("[planner.line_normal_radius_m] (default: 6)"));
  EXPECT_THAT(r.output, HasSubstr("(default: 1.5x the model's calibrated)"));
  EXPECT_THAT(r.output, HasSubstr("--axis-depths-mm A,B"));
  EXPECT_THAT(r.output, HasSubstr("(default: 4,8,12)"));
  EXPECT_THAT(r.output, HasSubstr("--pipeline-config FILE "));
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

// A folder for config files, removed at the end.
class GraspConfigToolTest : public ::testing::Test {
 protected:
  void SetUp() override { std::filesystem::create_directories(dir_); }
  void TearDown() override { std::filesystem::remove_all(dir_); }
  std::string Write(const std::string& name, const std::string& text) const {
    const std::string path = (dir_ / name).string();
    std::ofstream(path) << text;
    return path;
  }
  const std::filesystem::path dir_ = std::filesystem::temp_directory_path() /
                                     ("don_grasp_config_test_" + std::to_string(getpid()));
};

TEST_F(GraspConfigToolTest, PrintedConfigLoadsBackUnchanged) {
  const DonResult defaults = RunDon("grasp --print-pipeline-config 2>/dev/null; exit $?");
  ASSERT_EQ(defaults.exit_code, 0) << defaults.output;
  EXPECT_THAT(defaults.output, HasSubstr("\nsample-radius-mm: 35\n"));
  EXPECT_THAT(defaults.output, HasSubstr("\nlook-closer-distance-mm: 400\n"));
  const std::string printed = Write("defaults.yaml", defaults.output);
  const DonResult again = RunDon("grasp --pipeline-config " + printed +
                                 " --print-pipeline-config 2>/dev/null; exit $?");
  EXPECT_EQ(again.exit_code, 0) << again.output;
  EXPECT_EQ(again.output, defaults.output);
}

TEST_F(GraspConfigToolTest, FlagsGivenOverrideTheFileEvenAtTheirDefault) {
  const std::string config = Write("experiment.yaml", "sample-radius-mm: 20\nmax-samples: 7\n");
  const DonResult file = RunDon("grasp --pipeline-config " + config + " --print-pipeline-config");
  ASSERT_EQ(file.exit_code, 0) << file.output;
  EXPECT_THAT(file.output, HasSubstr("\nsample-radius-mm: 20\n"));
  EXPECT_THAT(file.output, HasSubstr("\nmax-samples: 7\n"));
  // --sample-radius-mm 35 is the default, and still wins over the file's 20.
  const DonResult flag = RunDon("grasp --sample-radius-mm 35 --pipeline-config " + config +
                                " --print-pipeline-config");
  ASSERT_EQ(flag.exit_code, 0) << flag.output;
  EXPECT_THAT(flag.output, HasSubstr("\nsample-radius-mm: 35\n"));
  EXPECT_THAT(flag.output, HasSubstr("\nmax-samples: 7\n"));
}

TEST_F(GraspConfigToolTest, BadConfigsAreNamedBeforeTheModelLoads) {
  const std::string run = "grasp --model no_such.pt --reference-scene no_such --pixel 1,1 ";
  const std::string unknown = Write("unknown.yaml", "max-samples: 7\nsample-radius: 30\n");
  DonResult r = RunDon(run + "--pipeline-config " + unknown);
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_THAT(r.output, HasSubstr("--pipeline-config " + unknown +
                                  ": line 2: unknown key 'sample-radius' (did you mean "
                                  "'sample-radius-mm'?)"));
  const std::string range = Write("range.yaml", "sample-radius-mm: 999\n");
  r = RunDon(run + "--pipeline-config " + range);
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_THAT(r.output, HasSubstr("sample-radius-mm: planner.sample_radius_m is 0.999"));
  r = RunDon(run + "--pipeline-config " + (dir_ / "missing.yaml").string());
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_THAT(r.output, HasSubstr("missing.yaml: no such pipeline config file"));
  // A flag out of range after a good file is named by the flag.
  r = RunDon(run + "--pipeline-config " + Write("good.yaml", "max-samples: 7\n") +
             " --max-samples 0");
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_THAT(r.output, HasSubstr("--max-samples: planner.max_samples is 0"));
  // An integer flag far out of range is refused before it is set (no cast of 1e30 to int).
  r = RunDon(run + "--max-samples 1e30");
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_THAT(r.output, HasSubstr("--max-samples: planner.max_samples is 1e+30"));
}

}  // namespace
}  // namespace don::testing
