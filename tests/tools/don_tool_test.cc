// Runs the real `don` executable and checks exit codes, messages and outputs.

#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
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

TEST(DonToolTest, TrainRejectsBadRanksWorldSizesAndRendezvous) {
  // Checked before any scene is read: the scene here does not exist.
  const std::string base = "train --scenes /no/such/scene --out /tmp/x ";
  Result r = RunDon(base + "--world-size 2 --rank 2 --rendezvous 127.0.0.1:29500");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.output.find("rank 2 outside 0..1"), std::string::npos) << r.output;
  r = RunDon(base + "--world-size 0");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.output.find("--world-size"), std::string::npos) << r.output;
  r = RunDon(base + "--world-size 2 --rank 1");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.output.find("rendezvous"), std::string::npos) << r.output;
  r = RunDon(base + "--world-size 2 --rank 1 --rendezvous node0");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.output.find("'node0' is not HOST:PORT"), std::string::npos) << r.output;
  r = RunDon(base + "--world-size 2 --rank 1 --rendezvous node0:99999");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.output.find("99999"), std::string::npos) << r.output;
}

// A port free on loopback now (bound, read and released; rank 0 binds it a moment later).
int FreeLoopbackPort() {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in address{};
  address.sin_family = AF_INET;
  address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  socklen_t length = sizeof(address);
  const bool ok = bind(fd, reinterpret_cast<sockaddr*>(&address), sizeof(address)) == 0 &&
                  getsockname(fd, reinterpret_cast<sockaddr*>(&address), &length) == 0;
  close(fd);
  return ok ? ntohs(address.sin_port) : -1;
}

// `don ARGS` started in the background, its stdout and stderr in `log`.
pid_t StartDon(const std::vector<std::string>& args, const fs::path& log) {
  const pid_t pid = fork();
  if (pid != 0) return pid;
  std::vector<char*> argv;
  argv.push_back(const_cast<char*>(DON_TOOL_PATH));
  for (const std::string& a : args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  if (!freopen(log.c_str(), "w", stdout) || !freopen(log.c_str(), "a", stderr)) _exit(126);
  execv(argv[0], argv.data());
  _exit(127);
}

// The exit code of `pid` within `limit` (-1: still running then, and killed).
int WaitFor(pid_t pid, std::chrono::milliseconds limit) {
  const auto deadline = std::chrono::steady_clock::now() + limit;
  while (std::chrono::steady_clock::now() < deadline) {
    int status = 0;
    if (waitpid(pid, &status, WNOHANG) == pid) {
      return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  kill(pid, SIGKILL);
  waitpid(pid, nullptr, 0);
  return -1;
}

// Issue 31, done-when 4: two-rank data-parallel training, rank 1 killed with SIGKILL mid-run.
// Rank 0 fails within the collective timeout with an error naming the lost rank connection
// (not a hang), and the same two commands again resume from rank 0's last checkpoint.
TEST(DonToolTest, TrainRankKilledFailsTheOtherWithinTheTimeoutAndTheRerunResumes) {
  const fs::path root = fs::temp_directory_path() / ("don_tool_dp_kill_" + std::to_string(getpid()));
  fs::remove_all(root);
  Result r = RunDon("collect --out " + (root / "scenes").string() +
                    " --objects mug --scenes 1 --duration-s 3 --seed 5");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  r = RunDon("process --scenes-root " + (root / "scenes").string() + " --no-overview");
  ASSERT_EQ(r.exit_code, 0) << r.output;

  const fs::path model = root / "model";
  const int kSteps = 40;
  const double kTimeoutS = 10;
  const auto rank_args = [&](int rank, int port) {
    return std::vector<std::string>{
        "train", "--scenes", (root / "scenes" / "scene_000").string(), "--out", model.string(),
        "--steps", std::to_string(kSteps), "--width", "128", "--threads", "1",
        "--checkpoint-every", "5", "--world-size", "2", "--rank", std::to_string(rank),
        "--rendezvous", "127.0.0.1:" + std::to_string(port), "--timeout", "10"};
  };
  int port = FreeLoopbackPort();
  ASSERT_GT(port, 0);
  const pid_t rank0 = StartDon(rank_args(0, port), root / "rank0.log");
  const pid_t rank1 = StartDon(rank_args(1, port), root / "rank1.log");
  ASSERT_GT(rank0, 0);
  ASSERT_GT(rank1, 0);
  int killed_at = -1;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::minutes(5);
  while (std::chrono::steady_clock::now() < deadline) {
    const int step = CheckpointStep(model);
    if (step >= 10) {
      killed_at = step;
      break;
    }
    for (pid_t pid : {rank0, rank1}) {
      int status = 0;
      ASSERT_EQ(waitpid(pid, &status, WNOHANG), 0)
          << "a rank exited before the first checkpoints: " << ReadFile(root / "rank0.log")
          << ReadFile(root / "rank1.log");
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  ASSERT_GE(killed_at, 10) << "no checkpoint within 5 minutes";
  ASSERT_EQ(kill(rank1, SIGKILL), 0);
  const auto killed = std::chrono::steady_clock::now();
  EXPECT_EQ(WaitFor(rank1, std::chrono::seconds(10)), 128 + SIGKILL);
  const int rank0_code = WaitFor(rank0, std::chrono::seconds(60));
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - killed).count();
  const std::string rank0_log = ReadFile(root / "rank0.log");
  ASSERT_NE(rank0_code, -1) << "rank 0 still running 60 s after rank 1 died: " << rank0_log;
  EXPECT_EQ(rank0_code, 1) << rank0_log;
  EXPECT_LT(seconds, kTimeoutS + 5) << rank0_log;
  EXPECT_NE(rank0_log.find("all-reduce of the gradients at step"), std::string::npos) << rank0_log;
  EXPECT_NE(rank0_log.find("another rank"), std::string::npos) << rank0_log;
  const int checkpoint = CheckpointStep(model);
  ASSERT_GE(checkpoint, killed_at);
  ASSERT_LT(checkpoint, kSteps) << "training finished before the kill; make it longer";
  EXPECT_FALSE(fs::exists(model / "model.pt"));
  std::printf("RESULT test=rank_killed killed_at_checkpoint=%d rank0_failed_after_s=%.2f "
              "timeout_s=%.0f\n", checkpoint, seconds, kTimeoutS);
  std::fflush(stdout);  // before the next fork, whose child would flush it again

  // The same two commands again: rank 0 resumes from its checkpoint, rank 1 from rank 0.
  port = FreeLoopbackPort();
  const pid_t again0 = StartDon(rank_args(0, port), root / "rerun0.log");
  const pid_t again1 = StartDon(rank_args(1, port), root / "rerun1.log");
  const int code0 = WaitFor(again0, std::chrono::minutes(5));
  const int code1 = WaitFor(again1, std::chrono::minutes(1));
  const std::string rerun0 = ReadFile(root / "rerun0.log"), rerun1 = ReadFile(root / "rerun1.log");
  ASSERT_EQ(code0, 0) << rerun0;
  ASSERT_EQ(code1, 0) << rerun1;
  EXPECT_NE(rerun0.find("resumed from " + std::to_string(checkpoint) + ","), std::string::npos)
      << rerun0;
  EXPECT_NE(rerun1.find("resumed_from=" + std::to_string(checkpoint) + " "), std::string::npos)
      << rerun1;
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
