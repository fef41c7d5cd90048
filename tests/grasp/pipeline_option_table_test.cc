// Pipeline configs (pipeline_option_table.h): the YAML map from the table's flag names to values
// in the flag's unit that `don grasp --pipeline-config` reads and --print-pipeline-config writes.
// (The table's ranges are checked in grasp_trial_test.cc, PipelineOptionTableTest.)

#include "core/grasp/pipeline_option_table.h"

#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <string>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace don::grasp {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;
using ::testing::StartsWith;

// Every table option of `a` and `b` equal (exactly), each mismatch named by its field.
void ExpectSameTableOptions(const GraspPipelineOptions& a, const GraspPipelineOptions& b) {
  for (const PipelineOption& option : PipelineOptionTable()) {
    EXPECT_EQ(option.get(a), option.get(b)) << option.field;
  }
}

// `yaml` applied over core's defaults: its status, and the options it left.
struct Applied {
  absl::Status status;
  GraspPipelineOptions options;
};
Applied ApplyToDefaults(const std::string& yaml) {
  Applied applied;
  applied.status = ApplyPipelineConfigYaml(yaml, &applied.options);
  return applied;
}

TEST(PipelineConfigTest, PrintedDefaultsLoadBackToTheSameOptions) {
  const GraspPipelineOptions defaults;
  const std::string yaml = PipelineConfigYaml(defaults);
  for (const PipelineOption& option : PipelineOptionTable()) {
    EXPECT_THAT(yaml, HasSubstr("\n" + option.flag + ": ")) << option.flag;
    EXPECT_THAT(yaml, HasSubstr(option.help + " [" + option.field + "; ")) << option.flag;
  }
  EXPECT_THAT(yaml, HasSubstr("\nsample-radius-mm: 35\n"));          // in the flag's unit, shortest
  EXPECT_THAT(yaml, HasSubstr("\nlook-closer-distance-mm: 400\n"));  // no exponent
  EXPECT_THAT(yaml, HasSubstr("\npad-compliance-mm: 1.5\n"));
  EXPECT_THAT(yaml, ::testing::Not(HasSubstr("e+")));
  EXPECT_THAT(yaml, HasSubstr("[planner.sample_radius_m; 1 to 200]\n"));

  // Read over options that differ in every table option, it restores every default.
  GraspPipelineOptions changed;
  for (const PipelineOption& option : PipelineOptionTable()) {
    option.set(changed, option.get(defaults) == option.max ? option.min : option.max);
  }
  ASSERT_TRUE(ApplyPipelineConfigYaml(yaml, &changed).ok())
      << ApplyPipelineConfigYaml(yaml, &changed);
  ExpectSameTableOptions(changed, defaults);
}

TEST(PipelineConfigTest, PrintedValuesReadBackExactlyAwayFromTheDefaults) {
  // Values with no short decimal in the flag's unit (a third of the range) still round-trip.
  GraspPipelineOptions odd;
  for (const PipelineOption& option : PipelineOptionTable()) {
    const double value = option.min + (option.max - option.min) / 3;
    option.set(odd, option.kind == PipelineOption::Kind::kNumber ? value : std::round(value));
  }
  const Applied read = ApplyToDefaults(PipelineConfigYaml(odd));
  ASSERT_TRUE(read.status.ok()) << read.status;
  ExpectSameTableOptions(read.options, odd);
}

TEST(PipelineConfigTest, SetsExactlyTheNamedOptionsInSiUnits) {
  const Applied read = ApplyToDefaults(
      "# an experiment\n"
      "sample-radius-mm: 30   # planner.sample_radius_m\n"
      "look-closer: true\n");
  ASSERT_TRUE(read.status.ok()) << read.status;
  EXPECT_DOUBLE_EQ(read.options.planner.sample_radius_m, 0.030);  // mm -> m
  EXPECT_TRUE(read.options.look_closer.enabled);
  GraspPipelineOptions expected;
  expected.planner.sample_radius_m = read.options.planner.sample_radius_m;
  expected.look_closer.enabled = true;
  ExpectSameTableOptions(read.options, expected);  // and nothing else changed
  // An empty config, or one of comments only, changes nothing.
  for (const char* empty : {"", "# nothing yet\n"}) {
    const Applied none = ApplyToDefaults(empty);
    EXPECT_TRUE(none.status.ok()) << none.status;
    ExpectSameTableOptions(none.options, GraspPipelineOptions());
  }
}

TEST(PipelineConfigTest, UnknownKeysAreNamedWithTheNearestKnownOne) {
  Applied read = ApplyToDefaults("max-samples: 7\nsample-radius: 30\n");
  EXPECT_EQ(read.status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(read.status.message()),
              HasSubstr("line 2: unknown key 'sample-radius' (did you mean 'sample-radius-mm'?)"));
  ExpectSameTableOptions(read.options, GraspPipelineOptions());  // unchanged on error
  // A field's name points to its flag.
  read = ApplyToDefaults("planner.sample_radius_m: 0.03\n");
  EXPECT_THAT(std::string(read.status.message()), HasSubstr("did you mean 'sample-radius-mm'?"));
  // A flag of `don grasp` that is not in the table (a list) is not a config key.
  read = ApplyToDefaults("contact-depths-mm: 5\n");
  EXPECT_EQ(read.status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(read.status.message()), HasSubstr("unknown key 'contact-depths-mm'"));
  read = ApplyToDefaults("max-samples: 7\nmax-samples: 8\n");
  EXPECT_THAT(std::string(read.status.message()), HasSubstr("line 2: max-samples is given twice"));
}

TEST(PipelineConfigTest, ValuesOfTheWrongTypeAreNamedByTheirKey) {
  for (const auto& [yaml, message] : std::vector<std::pair<std::string, std::string>>{
           {"sample-radius-mm: wide", "line 1: sample-radius-mm: 'wide' is not a number"},
           {"max-samples: 12.5", "line 1: max-samples: '12.5' is not a whole number"},
           {"vote: 2", "line 1: vote: '2' is not 0, 1, false or true"},
           {"vote: yes", "line 1: vote: 'yes' is not 0, 1, false or true"},
           {"min-width-mm: [1, 2]", "line 1: min-width-mm: expected a number, got a list or map"},
           {"min-width-mm:", "line 1: min-width-mm: expected a number, got nothing"},
           {"planner:\n  sample-radius-mm: 30", "unknown key 'planner'"}}) {
    const Applied read = ApplyToDefaults(yaml);
    EXPECT_EQ(read.status.code(), absl::StatusCode::kInvalidArgument) << yaml;
    EXPECT_THAT(std::string(read.status.message()), HasSubstr(message)) << yaml;
  }
}

TEST(PipelineConfigTest, OutOfRangeValuesNameTheKeyAndTheField) {
  const Applied read = ApplyToDefaults("max-samples: 7\n\nsample-radius-mm: 999\n");
  EXPECT_EQ(read.status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(read.status.message(),
            "line 3: sample-radius-mm: planner.sample_radius_m is 0.999; it must be in [0.001, "
            "0.2]");
  ExpectSameTableOptions(read.options, GraspPipelineOptions());
  // Too large for the integer field: named, not cast.
  const Applied huge = ApplyToDefaults("max-samples: 1e30\n");
  EXPECT_THAT(std::string(huge.status.message()),
              HasSubstr("line 1: max-samples: planner.max_samples is 1e+30; it must be in"));
}

TEST(PipelineConfigTest, MalformedYamlGivesTheLineAndColumn) {
  Applied read = ApplyToDefaults("max-samples: 7\nsample-radius-mm: [30\n");
  EXPECT_EQ(read.status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(read.status.message()), StartsWith("line "));
  EXPECT_THAT(std::string(read.status.message()), HasSubstr(", column "));
  EXPECT_THAT(std::string(read.status.message()), HasSubstr("invalid YAML"));
  read = ApplyToDefaults("- sample-radius-mm\n- 30\n");
  EXPECT_EQ(read.status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(read.status.message()),
              HasSubstr("expected a map of option flags to values"));
}

TEST(PipelineConfigTest, FilesAreReadAndTheirErrorsNamed) {
  const fs::path dir =
      fs::temp_directory_path() / ("don_pipeline_config_test_" + std::to_string(getpid()));
  fs::create_directories(dir);
  const fs::path good = dir / "good.yaml", bad = dir / "bad.yaml";
  std::ofstream(good) << "min-width-mm: 2\n";
  std::ofstream(bad) << "min-width-mm: 2\nmin-widht-mm: 3\n";

  GraspPipelineOptions options;
  ASSERT_TRUE(LoadPipelineConfigFile(good, &options).ok());
  EXPECT_DOUBLE_EQ(options.planner.min_width_m, 0.002);
  const absl::Status bad_status = LoadPipelineConfigFile(bad, &options);
  EXPECT_EQ(bad_status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(bad_status.message(), bad.string() +
                                      ": line 2: unknown key 'min-widht-mm' (did you mean "
                                      "'min-width-mm'?)");
  const absl::Status missing = LoadPipelineConfigFile(dir / "missing.yaml", &options);
  EXPECT_EQ(missing.code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(std::string(missing.message()), HasSubstr((dir / "missing.yaml").string()));
  EXPECT_EQ(LoadPipelineConfigFile(dir, &options).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_DOUBLE_EQ(options.planner.min_width_m, 0.002);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace don::grasp
