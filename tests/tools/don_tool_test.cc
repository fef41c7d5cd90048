// Runs the real `don` executable and checks exit codes, messages and outputs.

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <thread>
#include <vector>

#include "core/scene/scene_log.h"
#include "gtest/gtest.h"
#include "tests/tools/run_don.h"

namespace {
namespace fs = std::filesystem;

using Result = don::testing::DonResult;
using don::testing::RunDon;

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

std::string ReadFile(const fs::path& path) {
  std::ifstream in(path);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

// The step number in a training output's checkpoint, or -1 while there is none (the trainer swaps
// the folder in by renames, so a read can miss it for an instant).
int CheckpointStep(const fs::path& model_dir) {
  std::ifstream in(model_dir / "checkpoint" / "step");
  int step = -1;
  if (!(in >> step)) return -1;
  return step;
}

// kill -9 during `don train`, then the same command again: it continues from the last checkpoint
// and finishes, with one training-log row per step.
TEST(DonToolTest, TrainKilledWithSigkillResumesFromItsCheckpoint) {
  const fs::path root = fs::temp_directory_path() / ("don_tool_kill9_" + std::to_string(getpid()));
  fs::remove_all(root);
  Result r = RunDon("collect --out " + (root / "scenes").string() +
                    " --objects mug --scenes 1 --duration-s 3 --seed 5");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  r = RunDon("process --scenes-root " + (root / "scenes").string() + " --no-overview");
  ASSERT_EQ(r.exit_code, 0) << r.output;

  const fs::path model = root / "model";
  const int kSteps = 120;
  const std::vector<std::string> args = {
      DON_TOOL_PATH, "train", "--scenes", (root / "scenes" / "scene_000").string(), "--out",
      model.string(), "--steps", std::to_string(kSteps), "--width", "128", "--threads", "1",
      "--checkpoint-every", "10"};
  const pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    std::vector<char*> argv;
    for (const std::string& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    const std::string log_path = (root / "first_run.log").string();
    if (!freopen(log_path.c_str(), "w", stdout) || !freopen(log_path.c_str(), "a", stderr)) _exit(126);
    execv(argv[0], argv.data());
    _exit(127);
  }
  // Wait for a checkpoint past step 20, then kill -9 while it trains.
  int killed_at = -1;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::minutes(5);
  while (std::chrono::steady_clock::now() < deadline) {
    const int step = CheckpointStep(model);
    if (step >= 20) {
      killed_at = step;
      break;
    }
    int status = 0;
    ASSERT_EQ(waitpid(pid, &status, WNOHANG), 0)
        << "don train exited before its first checkpoints: " << ReadFile(root / "first_run.log");
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  ASSERT_EQ(kill(pid, SIGKILL), 0);
  int status = 0;
  ASSERT_EQ(waitpid(pid, &status, 0), pid);
  ASSERT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL) << "training ended on its own";
  ASSERT_GE(killed_at, 20) << "no checkpoint within 5 minutes";
  ASSERT_LT(CheckpointStep(model), kSteps) << "training finished before the kill; make it longer";
  EXPECT_FALSE(fs::exists(model / "model.pt"));

  // The same command again resumes and finishes.
  std::string command;
  for (size_t i = 1; i < args.size(); ++i) command += args[i] + " ";
  r = RunDon(command);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const size_t at = r.output.find("resumed from ");
  ASSERT_NE(at, std::string::npos) << r.output;
  const int resumed_from = std::stoi(r.output.substr(at + 13));
  EXPECT_GE(resumed_from, killed_at) << r.output;
  EXPECT_LT(resumed_from, kSteps) << r.output;
  EXPECT_TRUE(fs::exists(model / "model.pt"));
  EXPECT_EQ(CheckpointStep(model), kSteps);
  // One log row per step, 1..kSteps, with no gap or repeat at the resume.
  std::ifstream log(model / "training_log.csv");
  std::string line;
  std::getline(log, line);  // header
  int expected = 1;
  while (std::getline(log, line)) {
    ASSERT_EQ(std::stoi(line), expected) << line;
    ++expected;
  }
  EXPECT_EQ(expected, kSteps + 1);
  fs::remove_all(root);
}

}  // namespace
