// Data-parallel training over Gloo on loopback, with real processes: the ranks are this test
// executable started again (posix_spawn) in worker mode, each running Train with its rank.

#include "core/training/distributed.h"

#include <fcntl.h>
#include <netinet/in.h>
#include <signal.h>
#include <spawn.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <torch/torch.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "core/model/descriptor_net.h"
#include "core/training/trainer.h"
#include "gtest/gtest.h"
#include "tests/training/test_scenes.h"

extern char** environ;

namespace don::training {
namespace {
namespace fs = std::filesystem;

TEST(DistributedOptionsTest, RejectsBadRanksWorldSizesAndAddresses) {
  DistributedOptions o;
  EXPECT_TRUE(ValidateDistributedOptions(o).ok());  // one process, no rendezvous needed
  o.world_size = 0;
  EXPECT_NE(ValidateDistributedOptions(o).message().find("world size 0"), std::string::npos);
  o.world_size = 2;
  o.rank = 2;
  o.rendezvous = "127.0.0.1:29500";
  EXPECT_NE(ValidateDistributedOptions(o).message().find("rank 2 outside 0..1"),
            std::string::npos);
  o.rank = 1;
  EXPECT_TRUE(ValidateDistributedOptions(o).ok());
  o.rendezvous = "";
  EXPECT_NE(ValidateDistributedOptions(o).message().find("rendezvous"), std::string::npos);
  for (const char* bad : {"127.0.0.1", "127.0.0.1:", ":29500", "host:0", "host:70000",
                          "host:12ab", "::1:29500"}) {
    o.rendezvous = bad;
    const absl::Status status = ValidateDistributedOptions(o);
    EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument) << bad;
    EXPECT_NE(status.message().find(bad), std::string::npos) << status.message();
  }
  auto address = ParseRendezvous("[::1]:29501");
  ASSERT_TRUE(address.ok()) << address.status();
  EXPECT_EQ(address->host, "::1");
  EXPECT_EQ(address->port, 29501);
  address = ParseRendezvous("node-0.lab:1234");
  ASSERT_TRUE(address.ok());
  EXPECT_EQ(address->host, "node-0.lab");
}

// A port free on loopback now (bound, read and released; the ranks bind it a moment later).
int FreeLoopbackPort() {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in address{};
  address.sin_family = AF_INET;
  address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  address.sin_port = 0;
  socklen_t length = sizeof(address);
  if (bind(fd, reinterpret_cast<sockaddr*>(&address), sizeof(address)) != 0 ||
      getsockname(fd, reinterpret_cast<sockaddr*>(&address), &length) != 0) {
    close(fd);
    return -1;
  }
  close(fd);
  return ntohs(address.sin_port);
}

TEST(DataParallelGroupTest, RendezvousWithoutRankZeroFailsWithinTheTimeout) {
  DistributedOptions o;
  o.world_size = 2;
  o.rank = 1;
  o.rendezvous = absl::StrCat("127.0.0.1:", FreeLoopbackPort());
  o.timeout_s = 1.0;
  const auto start = std::chrono::steady_clock::now();
  const auto group = DataParallelGroup::Create(o);
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  ASSERT_FALSE(group.ok());
  EXPECT_EQ(group.status().code(), absl::StatusCode::kUnavailable);
  EXPECT_NE(group.status().message().find("rendezvous at " + o.rendezvous), std::string::npos)
      << group.status().message();
  EXPECT_NE(group.status().message().find("rank 0"), std::string::npos);
  EXPECT_LT(seconds, 10.0);
}

// The training setup every run of this file shares (the trainer tests' 64x48 scenes).
TrainerOptions TinyOptions(const std::vector<fs::path>& scenes, const fs::path& out) {
  TrainerOptions o;
  o.scenes = scenes;
  o.output_dir = out;
  o.dataset.image_width = 64;
  o.dataset.image_height = 48;
  o.dataset.min_pair_distance_m = 0.05;
  o.model.backbone = model::Backbone::kResNet18;
  o.model.descriptor_dim = 3;
  o.matches_per_pair = 200;
  o.num_threads = 1;
  o.seed = 3;
  return o;
}

std::string Environment(const char* name) {
  const char* value = std::getenv(name);
  return value ? value : "";
}

// Worker mode (run only as a child of the tests below, which set DON_DP_WORKER): one rank.
TEST(DataParallelWorker, DISABLED_RunRank) {
  if (Environment("DON_DP_WORKER").empty()) GTEST_SKIP() << "not started as a worker";
  std::vector<fs::path> scenes;
  for (const auto& s : absl::StrSplit(Environment("DON_DP_SCENES"), ',')) {
    scenes.emplace_back(std::string(s));
  }
  TrainerOptions o = TinyOptions(scenes, Environment("DON_DP_OUT"));
  o.steps = std::stoi(Environment("DON_DP_STEPS"));
  o.pairs_per_step = std::stoi(Environment("DON_DP_PAIRS"));
  o.checkpoint_every = std::stoi(Environment("DON_DP_CHECKPOINT_EVERY"));
  o.distributed.world_size = std::stoi(Environment("DON_DP_WORLD"));
  o.distributed.rank = std::stoi(Environment("DON_DP_RANK"));
  o.distributed.rendezvous = Environment("DON_DP_RENDEZVOUS");
  o.distributed.timeout_s = std::stod(Environment("DON_DP_TIMEOUT"));
  if (!Environment("DON_DP_SEED").empty()) o.seed = std::stoull(Environment("DON_DP_SEED"));
  const auto result = Train(o);
  if (!result.ok()) {
    std::fprintf(stderr, "WORKER_ERROR %s\n", result.status().ToString().c_str());
    std::fflush(stderr);
    std::_Exit(3);
  }
  std::printf("WORKER rank=%d steps=%d resumed_from=%d parameter_sum=%.12g allreduce_bytes=%lld\n",
              o.distributed.rank, result->steps, result->resumed_from_step,
              result->parameter_sum, static_cast<long long>(result->allreduce_bytes));
  std::fflush(stdout);
}

struct Worker {
  pid_t pid = -1;
  fs::path log;  // stdout and stderr
};

// Starts this executable in worker mode as `rank` of `world` (its output in out/../rank<R>.log).
Worker StartWorker(const std::vector<fs::path>& scenes, const fs::path& out, int rank, int world,
                   int port, int steps, int pairs, int checkpoint_every, double timeout_s,
                   uint64_t seed = 3) {
  Worker worker;
  worker.log = out.parent_path() / absl::StrCat(out.filename().string(), "_rank", rank, ".log");
  std::vector<std::string> scene_names;
  for (const auto& s : scenes) scene_names.push_back(s.string());
  std::vector<std::string> env = {
      "DON_DP_WORKER=1",
      "DON_DP_SCENES=" + absl::StrJoin(scene_names, ","),
      "DON_DP_OUT=" + out.string(),
      absl::StrCat("DON_DP_STEPS=", steps),
      absl::StrCat("DON_DP_PAIRS=", pairs),
      absl::StrCat("DON_DP_CHECKPOINT_EVERY=", checkpoint_every),
      absl::StrCat("DON_DP_WORLD=", world),
      absl::StrCat("DON_DP_RANK=", rank),
      absl::StrCat("DON_DP_RENDEZVOUS=127.0.0.1:", port),
      absl::StrCat("DON_DP_TIMEOUT=", timeout_s),
      absl::StrCat("DON_DP_SEED=", seed),
      "OMP_NUM_THREADS=1"};
  for (char** e = environ; *e != nullptr; ++e) {
    if (std::string(*e).rfind("DON_DP_", 0) != 0) env.push_back(*e);
  }
  std::vector<std::string> args = {"/proc/self/exe", "--gtest_filter=DataParallelWorker.*",
                                   "--gtest_also_run_disabled_tests"};
  std::vector<char*> argv, envp;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  for (auto& e : env) envp.push_back(e.data());
  envp.push_back(nullptr);
  posix_spawn_file_actions_t files;
  posix_spawn_file_actions_init(&files);
  posix_spawn_file_actions_addopen(&files, 1, worker.log.c_str(), O_WRONLY | O_CREAT | O_TRUNC,
                                   0644);
  posix_spawn_file_actions_adddup2(&files, 1, 2);
  // argv[0] = /proc/self/exe is resolved in the parent: this test executable.
  char self[4096];
  const ssize_t n = readlink("/proc/self/exe", self, sizeof(self) - 1);
  self[n > 0 ? n : 0] = '\0';
  if (posix_spawn(&worker.pid, self, &files, nullptr, argv.data(), envp.data()) != 0) {
    worker.pid = -1;
  }
  posix_spawn_file_actions_destroy(&files);
  return worker;
}

std::string ReadFile(const fs::path& path) {
  std::ifstream in(path);
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

// Waits for the worker up to `limit_s`; its exit code, or -1 when it had to be killed.
int Wait(const Worker& worker, double limit_s) {
  const auto deadline = std::chrono::steady_clock::now() +
                        std::chrono::milliseconds(static_cast<int64_t>(limit_s * 1000));
  while (std::chrono::steady_clock::now() < deadline) {
    int status = 0;
    if (waitpid(worker.pid, &status, WNOHANG) == worker.pid) {
      return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  kill(worker.pid, SIGKILL);
  waitpid(worker.pid, nullptr, 0);
  return -1;
}

// "key=value" from a worker's WORKER line.
double WorkerValue(const std::string& log, const std::string& key) {
  const size_t line = log.find("WORKER rank=");
  if (line == std::string::npos) return NAN;
  const size_t at = log.find(" " + key + "=", line);
  if (at == std::string::npos) return NAN;
  return std::stod(log.substr(at + key.size() + 2));
}

// The loss column of a training_log.csv.
std::vector<double> LossCurve(const fs::path& log) {
  std::vector<double> losses;
  std::istringstream text(ReadFile(log));
  std::string line;
  std::getline(text, line);  // header
  while (std::getline(text, line)) {
    const std::vector<std::string> fields = absl::StrSplit(line, ',');
    if (fields.size() > 1) losses.push_back(std::stod(fields[1]));
  }
  return losses;
}

class DataParallelTrainingTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    root_ = new fs::path(fs::temp_directory_path() / ("don_dp_test_" + std::to_string(getpid())));
    fs::remove_all(*root_);
    scenes_ = new std::vector<fs::path>(testing::MakeProcessedScenes(*root_, 2, 0.1));
  }
  static void TearDownTestSuite() {
    fs::remove_all(*root_);
    delete root_;
    delete scenes_;
  }
  static fs::path* root_;
  static std::vector<fs::path>* scenes_;
};
fs::path* DataParallelTrainingTest::root_ = nullptr;
std::vector<fs::path>* DataParallelTrainingTest::scenes_ = nullptr;

// Correlation of two curves, and their mean absolute difference.
struct CurveComparison {
  double mean_a = 0, mean_b = 0, mean_difference = 0, correlation = 0;
};
CurveComparison Compare(const std::vector<double>& a, const std::vector<double>& b) {
  CurveComparison c;
  const double n = static_cast<double>(a.size());
  for (size_t i = 0; i < a.size(); ++i) {
    c.mean_a += a[i] / n;
    c.mean_b += b[i] / n;
  }
  double covariance = 0, variance_a = 0, variance_b = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    c.mean_difference += std::abs(a[i] - b[i]) / n;
    covariance += (a[i] - c.mean_a) * (b[i] - c.mean_b);
    variance_a += (a[i] - c.mean_a) * (a[i] - c.mean_a);
    variance_b += (b[i] - c.mean_b) * (b[i] - c.mean_b);
  }
  c.correlation = covariance / std::sqrt(variance_a * variance_b);
  return c;
}

// Trains `single` in this process while two worker ranks of `pairs_per_rank` pairs train into
// parallel_dir (rank r with seed seeds[r]); checks both ranks exited 0 with equal weights and
// rank 0 alone wrote the outputs. Returns the reference's and rank 0's loss curves.
void TrainOneAndTwoRanks(const std::vector<fs::path>& scenes, const TrainerOptions& single,
                         const fs::path& parallel_dir, int pairs_per_rank,
                         const std::vector<uint64_t>& seeds, std::vector<double>* one,
                         std::vector<double>* two) {
  const int port = FreeLoopbackPort();
  ASSERT_GT(port, 0);
  std::vector<Worker> ranks;
  for (int rank = 0; rank < 2; ++rank) {
    ranks.push_back(StartWorker(scenes, parallel_dir, rank, 2, port, single.steps,
                                pairs_per_rank, single.checkpoint_every, 60.0, seeds[rank]));
    ASSERT_GT(ranks.back().pid, 0);
  }
  const auto reference = Train(single);
  ASSERT_TRUE(reference.ok()) << reference.status();
  std::vector<std::string> logs;
  for (const Worker& worker : ranks) {
    const int code = Wait(worker, 600);
    logs.push_back(ReadFile(worker.log));
    ASSERT_EQ(code, 0) << logs.back();
  }
  // Both ranks ended with the same weights (they started from rank 0's and took the same steps).
  const double sum0 = WorkerValue(logs[0], "parameter_sum");
  const double sum1 = WorkerValue(logs[1], "parameter_sum");
  EXPECT_NEAR(sum0, sum1, 1e-6 * std::abs(sum0)) << logs[0] << logs[1];
  EXPECT_GT(WorkerValue(logs[0], "allreduce_bytes"), 4 * 1e6);  // ResNet-18's ~11 M values
  EXPECT_TRUE(fs::exists(parallel_dir / "model.pt"));
  EXPECT_TRUE(fs::exists(parallel_dir / "checkpoint" / "step"));
  *one = LossCurve(single.output_dir / "training_log.csv");
  *two = LossCurve(parallel_dir / "training_log.csv");
  ASSERT_EQ(one->size(), static_cast<size_t>(single.steps));
  ASSERT_EQ(two->size(), static_cast<size_t>(single.steps));
}

// Root-mean-square difference of two models' parameters.
double ParameterDistance(const fs::path& a, const fs::path& b) {
  auto one = model::LoadDescriptorNet(a.string());
  auto two = model::LoadDescriptorNet(b.string());
  if (!one.ok() || !two.ok()) return NAN;
  const auto p1 = (*one)->parameters(), p2 = (*two)->parameters();
  if (p1.size() != p2.size()) return NAN;
  double squared = 0, count = 0;
  for (size_t i = 0; i < p1.size(); ++i) {
    squared += (p1[i] - p2[i]).pow(2).sum().item<double>();
    count += static_cast<double>(p1[i].numel());
  }
  return std::sqrt(squared / count);
}

// The mechanics, exactly: when both ranks draw the same pair (rank 1's seed chosen so that its
// pair 1 has the seed of rank 0's pair 0), the averaged gradient (g + g) / 2 is g bit for bit,
// so two ranks must train exactly like one process of that one pair: start from rank 0's
// weights, average, step in lockstep, report the ranks' mean loss.
TEST_F(DataParallelTrainingTest, TwoRanksOfTheSamePairTrainExactlyLikeOneRank) {
  ASSERT_EQ(scenes_->size(), 2u);
  TrainerOptions single = TinyOptions(*scenes_, *root_ / "exact_single");
  single.steps = 20;
  single.pairs_per_step = 1;
  single.checkpoint_every = 10;
  // Rank 1 (global pair 1) seeded so that seed * 1000003 + 0x9E3779B9 = 3 * 1000003 (mod 2^32).
  uint32_t inverse = 1000003u;  // Newton's iteration for the inverse of an odd number mod 2^32
  for (int i = 0; i < 5; ++i) inverse *= 2u - 1000003u * inverse;
  const uint32_t seed1 = (3u * 1000003u - 0x9E3779B9u) * inverse;
  std::vector<double> one, two;
  TrainOneAndTwoRanks(*scenes_, single, *root_ / "exact_parallel", 1, {3, seed1}, &one, &two);
  if (HasFatalFailure()) return;
  for (size_t i = 0; i < one.size(); ++i) {
    EXPECT_NEAR(one[i], two[i], 1e-5 * one[i]) << "step " << i + 1;
  }
  const double distance = ParameterDistance(*root_ / "exact_single" / "model.pt",
                                            *root_ / "exact_parallel" / "model.pt");
  std::printf("RESULT test=same_pair_two_ranks_vs_one rms_parameter_difference=%.3g\n", distance);
  EXPECT_LT(distance, 1e-6);
}

// Issue 31, done-when 2: two ranks of one pair each against one process of two pairs, the same
// pairs (pair k of a step has its own seed), 50 steps. The per-step loss varies several-fold
// from pair to pair, so correlated curves show the same pairs were seen; what differs is
// BatchNorm, which normalises over each rank's 2 images instead of all 4 (at 64x48 its deep
// layers see a few values per channel, so single steps differ by tens of percent, as with DDP
// without SyncBatchNorm); the mean loss over the run agrees closely.
TEST_F(DataParallelTrainingTest, TwoRanksMatchOneRankWithTheSameGlobalBatch) {
  ASSERT_EQ(scenes_->size(), 2u);
  TrainerOptions single = TinyOptions(*scenes_, *root_ / "single");
  single.steps = 50;
  single.pairs_per_step = 2;
  single.checkpoint_every = 25;
  std::vector<double> one, two;
  TrainOneAndTwoRanks(*scenes_, single, *root_ / "parallel", 1, {3, 3}, &one, &two);
  if (HasFatalFailure()) return;
  const CurveComparison c = Compare(one, two);
  const double distance =
      ParameterDistance(*root_ / "single" / "model.pt", *root_ / "parallel" / "model.pt");
  std::printf("RESULT test=two_ranks_vs_one steps=50 mean_loss_one=%.5f mean_loss_two=%.5f "
              "mean_abs_step_difference=%.5f correlation=%.3f rms_parameter_difference=%.3g\n",
              c.mean_a, c.mean_b, c.mean_difference, c.correlation, distance);
  EXPECT_NEAR(c.mean_b, c.mean_a, 0.05 * c.mean_a);
  EXPECT_GT(c.correlation, 0.3);
  EXPECT_LT(c.mean_difference, 0.4 * c.mean_a);
  // Adam moves every weight by about the learning rate per step whatever its gradient's size,
  // so weights with tiny gradients wander apart; the bound is 50 steps * lr.
  EXPECT_LT(distance, 50 * single.learning_rate);
}

}  // namespace
}  // namespace don::training
