// Every `don` command answers --help and -h on stdout with exit 0, listing every flag its parser
// accepts, each flag that takes a value with its default or "required" (issue 27); an unknown
// flag is a usage error (exit 2) that names it. The commands are the ones `don --help` lists.

#include "tests/common/command_help.h"

#include <string>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/tools/run_don.h"

namespace don::testing {
namespace {

using ::testing::HasSubstr;
using ::testing::StartsWith;

// `don ARGS` with only its stdout, or only its stderr, captured (RunDon appends its own 2>&1,
// which then applies to `exit`).
DonResult Stdout(const std::string& args) { return RunDon(args + " 2>/dev/null; exit $?"); }
DonResult Stderr(const std::string& args) { return RunDon(args + " 2>&1 >/dev/null; exit $?"); }

TEST(CommandHelpTest, DonListsItsCommandsOnStdout) {
  const DonResult help = Stdout("--help");
  EXPECT_EQ(help.exit_code, 0);
  EXPECT_THAT(CommandColumn(help.output),
              ::testing::IsSupersetOf({"objects", "collect", "process", "train", "evaluate",
                                       "scatter", "keypoints", "grasp"}))
      << help.output;
  EXPECT_EQ(Stdout("-h").output, help.output);
  EXPECT_EQ(Stdout("grasp -h").output, Stdout("grasp --help").output);
  // Without a command: the usage on stderr, exit 2.
  const DonResult bare = Stderr("");
  EXPECT_EQ(bare.exit_code, 2);
  EXPECT_THAT(bare.output, HasSubstr("commands:"));
}

TEST(CommandHelpTest, EveryDonCommandListsEveryFlagItAcceptsWithItsDefault) {
  const std::vector<std::string> commands = CommandColumn(Stdout("--help").output);
  ASSERT_GE(commands.size(), 8u);
  for (const std::string& command : commands) {
    SCOPED_TRACE("don " + command);
    const DonResult help = Stdout(command + " --help");
    EXPECT_EQ(help.exit_code, 0);
    EXPECT_THAT(help.output, StartsWith("usage: don " + command));
    // (-h is the same as --help: DonListsItsCommandsOnStdout and `don grasp -h` below.)

    const DonResult unknown = Stderr(command + " --" + kNoSuchFlag + "=1");
    EXPECT_EQ(unknown.exit_code, 2);
    EXPECT_THAT(unknown.output, HasSubstr(std::string("unknown flag --") + kNoSuchFlag));
    const std::vector<std::string> flags = KnownFlags(unknown.output);
    EXPECT_FALSE(flags.empty()) << unknown.output;
    for (const std::string& flag : flags) {
      const std::string line = FlagLine(help.output, flag);
      EXPECT_FALSE(line.empty()) << "--" << flag << " is accepted but not in:\n" << help.output;
      if (TakesValue(line)) EXPECT_TRUE(StatesDefault(line)) << "--" << flag << line;
    }
  }
}

}  // namespace
}  // namespace don::testing
