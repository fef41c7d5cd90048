// Unit tests of donctl's pieces that need no server: flag parsing, exit codes, .npy headers,
// descriptor pictures, progress lines, and usage errors of the whole command line.

#include <cstring>
#include <sstream>
#include <string>
#include <vector>

#include "absl/strings/str_join.h"
#include "client/command_line.h"
#include "client/context.h"
#include "client/descriptor_image.h"
#include "client/exit_codes.h"
#include "client/npy_writer.h"
#include "client/output.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/common/command_help.h"

namespace don::client {
namespace {

using ::testing::HasSubstr;
using Kind = FlagSpec::Kind;

const std::vector<FlagSpec> kSpecs = {
    {"steps", Kind::kInt, "N", ""},      {"rate", Kind::kDouble, "X", ""},
    {"json", Kind::kBool, "", ""},       {"scene", Kind::kString, "S", "", "", true},
    {"name", Kind::kString, "TEXT", ""},
};

TEST(ParseFlagsTest, ReadsBothFormsRepeatsAndPositionalsInOrder) {
  auto parsed = ParseFlags({"train", "--steps=12", "--scene", "a", "x", "--json", "--scene=b",
                            "--rate", "0.5", "--", "--not-a-flag"},
                           kSpecs);
  ASSERT_TRUE(parsed.ok()) << parsed.status();
  EXPECT_EQ(parsed->Int("steps"), 12);
  EXPECT_DOUBLE_EQ(parsed->Double("rate"), 0.5);
  EXPECT_TRUE(parsed->Bool("json"));
  EXPECT_THAT(parsed->All("scene"), ::testing::ElementsAre("a", "b"));
  EXPECT_THAT(parsed->positionals(), ::testing::ElementsAre("train", "x", "--not-a-flag"));
  EXPECT_EQ(parsed->String("name", "fallback"), "fallback");
  parsed->DropLeadingPositionals(1);
  EXPECT_THAT(parsed->positionals(), ::testing::ElementsAre("x", "--not-a-flag"));
}

TEST(ParseFlagsTest, ErrorsNameTheFlag) {
  auto bad_int = ParseFlags({"--steps=ten"}, kSpecs);
  EXPECT_THAT(bad_int.status().message(), HasSubstr("--steps: \"ten\" is not an integer"));
  EXPECT_THAT(ParseFlags({"--rate=fast"}, kSpecs).status().message(), HasSubstr("--rate"));
  EXPECT_THAT(ParseFlags({"--bogus=1"}, kSpecs).status().message(),
              HasSubstr("unknown flag --bogus"));
  EXPECT_THAT(ParseFlags({"--steps"}, kSpecs).status().message(),
              HasSubstr("--steps needs a value"));
  EXPECT_THAT(ParseFlags({"--name=a", "--name=b"}, kSpecs).status().message(),
              HasSubstr("--name was given more than once"));
  EXPECT_THAT(ParseFlags({"--json=maybe"}, kSpecs).status().message(), HasSubstr("--json"));
  EXPECT_FALSE(ParseFlags({"--json=false"}, kSpecs)->Bool("json"));
}

TEST(ExitCodeTest, MapsTheDocumentedCodes) {
  EXPECT_EQ(ExitCodeFor(grpc::StatusCode::OK), 0);
  EXPECT_EQ(ExitCodeFor(grpc::StatusCode::INVALID_ARGUMENT), 2);
  EXPECT_EQ(ExitCodeFor(grpc::StatusCode::NOT_FOUND), 3);
  EXPECT_EQ(ExitCodeFor(grpc::StatusCode::FAILED_PRECONDITION), 4);
  EXPECT_EQ(ExitCodeFor(grpc::StatusCode::UNAVAILABLE), 1);
  EXPECT_EQ(ExitCodeFor(grpc::StatusCode::ABORTED), 1);
  EXPECT_EQ(StatusCodeName(grpc::StatusCode::FAILED_PRECONDITION), "FAILED_PRECONDITION");
}

TEST(NpyTest, HeaderIsNumpyVersionOneAlignedTo64) {
  const std::string header = NpyHeader("<f4", {48, 64, 3});
  EXPECT_EQ(header.size() % 64, 0u);
  EXPECT_EQ(header.substr(0, 8), std::string("\x93NUMPY\x01\x00", 8));
  const size_t dict_length = static_cast<uint8_t>(header[8]) | (static_cast<uint8_t>(header[9]) << 8);
  EXPECT_EQ(dict_length + 10, header.size());
  EXPECT_THAT(header, HasSubstr("{'descr': '<f4', 'fortran_order': False, 'shape': (48, 64, 3), }"));
  EXPECT_EQ(header.back(), '\n');
  EXPECT_THAT(NpyHeader("<f4", {5}), HasSubstr("'shape': (5,)"));
}

std::string Floats(const std::vector<float>& values) {
  std::string bytes(values.size() * 4, '\0');
  std::memcpy(bytes.data(), values.data(), bytes.size());
  return bytes;
}

TEST(DescriptorImageTest, FirstThreeChannelsAreStretchedPerChannel) {
  // 2x1 image, D = 4: channel 0 goes 0 -> 1, channel 1 goes 5 -> 3, channel 2 constant.
  const std::string data = Floats({0, 5, 7, 9, 1, 3, 7, 9});
  auto rgb = DescriptorsToRgb(data, 1, 2, 4, DescriptorVisualisation::kFirstThree);
  ASSERT_TRUE(rgb.ok()) << rgb.status();
  ASSERT_EQ(rgb->type(), CV_8UC3);
  EXPECT_EQ(rgb->at<cv::Vec3b>(0, 0), cv::Vec3b(0, 255, 127));
  EXPECT_EQ(rgb->at<cv::Vec3b>(0, 1), cv::Vec3b(255, 0, 127));
}

TEST(DescriptorImageTest, PcaColoursFollowTheMainDirectionOfVariation) {
  // 4x4 pixels, D = 5, descriptors along one direction plus a tiny second one: the first PCA
  // channel orders the pixels by their position along the main direction.
  std::vector<float> values;
  for (int i = 0; i < 16; ++i) {
    const float t = static_cast<float>(i);
    values.insert(values.end(), {t, 2 * t, 0.01f * (i % 2), -t, 0.5f});
  }
  auto rgb = DescriptorsToRgb(Floats(values), 4, 4, 5, DescriptorVisualisation::kPca);
  ASSERT_TRUE(rgb.ok()) << rgb.status();
  int previous = -1;
  for (int i = 0; i < 16; ++i) {
    const int red = rgb->at<cv::Vec3b>(i / 4, i % 4)[0];
    EXPECT_GE(red, previous) << "pixel " << i;
    previous = red;
  }
  EXPECT_EQ(rgb->at<cv::Vec3b>(0, 0)[0], 0);
  EXPECT_EQ(rgb->at<cv::Vec3b>(3, 3)[0], 255);
  EXPECT_FALSE(DescriptorsToRgb("abc", 4, 4, 5, DescriptorVisualisation::kPca).ok());
}

TEST(OutputTest, ProgressLineOfATrainingJob) {
  v1::Job job;
  job.set_name("jobs/t");
  job.set_state(v1::JOB_STATE_RUNNING);
  v1::TrainingProgress* p = job.mutable_training()->mutable_progress();
  p->set_step(12);
  p->set_total_steps(50);
  p->set_loss(0.123456);
  p->set_hard_negative_rate(0.25);
  p->set_steps_per_second(2.5);
  p->set_eta_s(185);
  EXPECT_EQ(ProgressLine(job), "step 12/50  loss 0.1235  hard-neg 0.250  2.50 steps/s  ETA 3m05s");
  job.clear_training();
  job.mutable_progress()->set_fraction(0.42);
  job.mutable_progress()->set_message("scene 1/2");
  EXPECT_EQ(ProgressLine(job), "RUNNING  42%  scene 1/2");
  EXPECT_EQ(FormatDuration(7300), "2h01m");
}

TEST(OutputTest, ProgressPrinterOffATerminalPrintsWholeLines) {
  std::ostringstream out;
  ProgressPrinter printer(out, /*terminal=*/false);
  v1::Job job;
  job.set_name("jobs/a");
  job.set_state(v1::JOB_STATE_RUNNING);
  printer.Update(job);
  job.mutable_progress()->set_fraction(1);
  job.set_state(v1::JOB_STATE_SUCCEEDED);
  printer.Update(job);  // within the second: held back, then printed by Finish
  printer.Finish();
  EXPECT_EQ(out.str(), "jobs/a  RUNNING   0%\njobs/a  SUCCEEDED 100%\n");
}

struct Outcome {
  int code;
  std::string out, err;
};

Outcome RunLocal(const std::vector<std::string>& args) {
  std::ostringstream out, err;
  const int code = RunDonctl(args, out, err, /*err_is_terminal=*/false);
  return {code, out.str(), err.str()};
}

TEST(RunDonctlTest, UsageErrorsExitTwoNamingTheProblem) {
  Outcome run = RunLocal({});
  EXPECT_EQ(run.code, 2);
  EXPECT_THAT(run.err, HasSubstr("a command is required"));
  run = RunLocal({"frobnicate"});
  EXPECT_EQ(run.code, 2);
  EXPECT_THAT(run.err, HasSubstr("unknown command \"frobnicate\""));
  run = RunLocal({"scenes", "shred"});
  EXPECT_EQ(run.code, 2);
  EXPECT_THAT(run.err, HasSubstr("one of: collect, delete, frames, get, import, list, process"));
  run = RunLocal({"train", "--steps=ten", "--scene=a"});
  EXPECT_EQ(run.code, 2);
  EXPECT_THAT(run.err, HasSubstr("--steps: \"ten\" is not an integer"));
  run = RunLocal({"scenes", "get"});
  EXPECT_EQ(run.code, 2);
  EXPECT_THAT(run.err, HasSubstr("expects SCENE"));
  run = RunLocal({"train", "--server=127.0.0.1:1"});
  EXPECT_EQ(run.code, 2);
  EXPECT_THAT(run.err, HasSubstr("--scene is required"));
  run = RunLocal({"descriptors", "compute", "--model=m", "--json"});
  EXPECT_EQ(run.code, 2);
  EXPECT_THAT(run.err, HasSubstr("\"exit_code\":2"));
  EXPECT_THAT(run.err, HasSubstr("--frame"));
}

TEST(RunDonctlTest, HelpExitsZero) {
  Outcome run = RunLocal({"--help"});
  EXPECT_EQ(run.code, 0);
  EXPECT_THAT(run.out, HasSubstr("scenes collect"));
  EXPECT_THAT(run.out, HasSubstr("grasp point REFERENCE"));
  run = RunLocal({"train", "--help"});
  EXPECT_EQ(run.code, 0);
  EXPECT_THAT(run.out, HasSubstr("--steps=N"));
}

// Every command `donctl --help` lists answers --help and -h on stdout with exit 0, listing every
// flag it accepts (its own and the global ones), each flag that takes a value with its default
// or "required"; an unknown flag is a usage error (exit 2) that names it (issue 27). The accepted
// flags are the ones the parser's unknown-flag message names.
TEST(RunDonctlTest, EveryCommandsHelpListsEveryFlagItAcceptsWithItsDefault) {
  const Outcome usage = RunLocal({"--help"});
  const std::vector<std::string> entries = ::don::testing::CommandColumn(usage.out);
  ASSERT_GE(entries.size(), 30u) << usage.out;
  for (const std::string& entry : entries) {
    const std::vector<std::string> words = ::don::testing::CommandWords(entry);
    const std::string name = absl::StrJoin(words, " ");
    SCOPED_TRACE("donctl " + name);
    ASSERT_FALSE(words.empty()) << entry;
    std::vector<std::string> args = words;
    args.push_back("--help");
    const Outcome help = RunLocal(args);
    EXPECT_EQ(help.code, 0);
    EXPECT_THAT(help.out, ::testing::StartsWith("usage: donctl " + name));
    EXPECT_EQ(help.err, "");
    args.back() = "-h";
    EXPECT_EQ(RunLocal(args).out, help.out);

    args.back() = std::string("--") + ::don::testing::kNoSuchFlag + "=1";
    const Outcome unknown = RunLocal(args);
    EXPECT_EQ(unknown.code, 2);
    EXPECT_THAT(unknown.err,
                HasSubstr(std::string("unknown flag --") + ::don::testing::kNoSuchFlag));
    const std::vector<std::string> flags = ::don::testing::KnownFlags(unknown.err);
    EXPECT_FALSE(flags.empty()) << unknown.err;
    for (const std::string& flag : flags) {
      const std::string line = ::don::testing::FlagLine(help.out, flag);
      EXPECT_FALSE(line.empty()) << "--" << flag << " is accepted but not in:\n" << help.out;
      if (::don::testing::TakesValue(line)) {
        EXPECT_TRUE(::don::testing::StatesDefault(line)) << "--" << flag << line;
      }
    }
  }
}

TEST(RunDonctlTest, AnUnreachableServerIsReportedWithAHint) {
  Outcome run = RunLocal({"--server=127.0.0.1:1", "--timeout-s=5", "robot", "status"});
  EXPECT_EQ(run.code, 1);
  EXPECT_THAT(run.err, HasSubstr("UNAVAILABLE"));
  EXPECT_THAT(run.err, HasSubstr("is don_server running at 127.0.0.1:1"));
}

}  // namespace
}  // namespace don::client
