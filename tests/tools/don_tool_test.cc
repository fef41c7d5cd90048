// Runs the real `don` executable and checks exit codes, messages and outputs.

#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <cstdio>
#include <filesystem>
#include <string>

#include "core/scene/scene_log.h"
#include "gtest/gtest.h"

namespace {
namespace fs = std::filesystem;

struct Result {
  int exit_code;
  std::string output;
};

Result RunDon(const std::string& args) {
  const std::string command = std::string(DON_TOOL_PATH) + " " + args + " 2>&1";
  FILE* pipe = popen(command.c_str(), "r");
  std::string output;
  std::array<char, 4096> buffer;
  while (size_t n = fread(buffer.data(), 1, buffer.size(), pipe)) output.append(buffer.data(), n);
  const int status = pclose(pipe);
  return {WEXITSTATUS(status), output};
}

TEST(DonToolTest, ObjectsListsTheLibrary) {
  const Result result = RunDon("objects --category shoe");
  ASSERT_EQ(result.exit_code, 0) << result.output;
  EXPECT_NE(result.output.find("sneakers"), std::string::npos) << result.output;
}

TEST(DonToolTest, CollectWritesScenesGroundTruthAndContactSheet) {
  const fs::path out = fs::temp_directory_path() / ("don_tool_collect_" + std::to_string(getpid()));
  fs::remove_all(out);
  const Result result =
      RunDon("collect --out " + out.string() + " --objects mug --scenes 2 --duration-s 1 --seed 3");
  ASSERT_EQ(result.exit_code, 0) << result.output;
  EXPECT_NE(result.output.find("RESULT scene=scene_001"), std::string::npos) << result.output;
  for (const char* name : {"scene_000", "scene_001"}) {
    auto log = don::scene::SceneLog::Open(out / name);
    ASSERT_TRUE(log.ok()) << log.status();
    ASSERT_GT(log->frames().size(), 2u);
    EXPECT_TRUE(log->HasImages(log->FrameIndices().front()));
    EXPECT_TRUE(fs::exists(out / name / "contact_sheet.png"));
    EXPECT_TRUE(fs::exists(out / name / "ground_truth" / "world.yaml"));
    // Ground truth stays out of the training log.
    EXPECT_FALSE(fs::exists(out / name / "processed" / "ground_truth"));
  }
  // Collecting into the same folder again is refused, leaving the scenes intact.
  const Result again = RunDon("collect --out " + out.string() + " --objects mug --scenes 1");
  EXPECT_EQ(again.exit_code, 2);
  EXPECT_NE(again.output.find("already holds"), std::string::npos) << again.output;
  fs::remove_all(out);
}

TEST(DonToolTest, BadRequestsGiveClearErrorsAndExitCodes) {
  Result r = RunDon("collect --out /tmp/x --objects no_such_object");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.output.find("no_such_object"), std::string::npos) << r.output;
  r = RunDon("collect --out /tmp/x --objects mug --scenes 0");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.output.find("--scenes"), std::string::npos) << r.output;
  r = RunDon("collect --out /tmp/x --objects mug --duration-s 0");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.output.find("--duration-s"), std::string::npos) << r.output;
  r = RunDon("collect --out /proc/no_write/here --objects mug --scenes 1");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.output.find("/proc/no_write/here"), std::string::npos) << r.output;
  r = RunDon("collect --objects mug");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.output.find("--out"), std::string::npos) << r.output;
  r = RunDon("collect --out /tmp/x --objects mug --bogus 1");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.output.find("--bogus"), std::string::npos) << r.output;
  r = RunDon("frobnicate");
  EXPECT_EQ(r.exit_code, 2);
}

}  // namespace
