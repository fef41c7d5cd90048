// A data-parallel training job over two don_server processes against a one-process job, on
// loopback (SubmitTrainingRequest.world_size, server/training_runner.h):
//   1. a real PostgreSQL server (tests/server/postgres_process.h) and two don_server processes
//      with --job_store=postgresql://... sharing one data root, each with one training worker
//      and --torch_threads=1 (one thread per rank);
//   2. two processed 64x48 scenes of a box in the shared registry (the server tests' tiny
//      training: ResNet-18 + FPN, D = 3, tests/server/training_fixture.h);
//   3. a one-rank job of STEPS steps, then a two-rank job of STEPS steps (PAIRS pairs per step
//      and rank: the two-rank job trains twice the pairs per step), one after the other.
//
//   build/server_data_parallel_bench [--steps=30] [--pairs=1]
//
// Ends with one line (steps/s over each job's run, as its TrainingResult.progress reports it):
//   RESULT steps=30 pairs_per_rank=1 one_rank_steps_per_s=.. two_ranks_steps_per_s=..
//     one_rank_pairs_per_s=.. two_ranks_pairs_per_s=.. pairs_speedup=.. two_ranks_servers=a,b

#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/numbers.h"
#include "proto/don/v1/jobs.grpc.pb.h"
#include "proto/don/v1/training.grpc.pb.h"
#include "server/log.h"
#include "server/postgres_db.h"
#include "tests/server/postgres_process.h"
#include "tests/server/server_process.h"
#include "tests/server/training_fixture.h"

namespace {
namespace fs = std::filesystem;
namespace v1 = don::v1;

// Submits `request` to `channel` and waits for it to end; the final job (empty name on error).
v1::Job RunJob(const std::shared_ptr<grpc::Channel>& channel,
               const v1::SubmitTrainingRequest& request) {
  auto training = v1::TrainingService::NewStub(channel);
  v1::Job job;
  {
    grpc::ClientContext context;
    const grpc::Status status = training->SubmitTraining(&context, request, &job);
    if (!status.ok()) {
      std::fprintf(stderr, "SubmitTraining: %s\n", status.error_message().c_str());
      return {};
    }
  }
  const std::string name = job.name();
  while (job.state() < v1::JOB_STATE_SUCCEEDED) {
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    grpc::ClientContext context;
    v1::GetTrainingRequest get;
    get.set_name(name);
    if (!training->GetTraining(&context, get, &job).ok()) return {};
  }
  return job;
}

int Main(int argc, char** argv) {
  int steps = 30, pairs = 1;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    if (arg.rfind("--steps=", 0) == 0 && absl::SimpleAtoi(arg.substr(8), &steps) && steps > 0) {
      continue;
    }
    if (arg.rfind("--pairs=", 0) == 0 && absl::SimpleAtoi(arg.substr(8), &pairs) && pairs > 0) {
      continue;
    }
    std::fprintf(stderr, "usage: server_data_parallel_bench [--steps=N] [--pairs=N]\n");
    return 2;
  }
  don::server::SetLoggingEnabled(false);
  don::server::testing::PostgresProcess postgres;
  if (!postgres.ok()) {
    std::fprintf(stderr, "no PostgreSQL server: %s\n", postgres.error().c_str());
    return 1;
  }
  if (!postgres.CreateDatabase("dp_bench")) return 1;
  const std::string uri = postgres.Uri("dp_bench");
  const fs::path root = fs::temp_directory_path() / ("don_dp_bench_" + std::to_string(getpid()));
  fs::remove_all(root);
  std::vector<std::string> scenes;
  {
    auto db = don::server::PostgresDb::Open(uri);
    if (!db.ok()) return 1;
    scenes = don::server::testing::ImportProcessedScenesInto(db->get(), root / "data", 2);
  }
  if (scenes.size() != 2) return 1;
  std::vector<std::unique_ptr<don::server::testing::ServerProcess>> servers;
  for (const std::string id : {"a", "b"}) {
    servers.push_back(std::make_unique<don::server::testing::ServerProcess>(
        root / "data", root / (id + ".log"),
        std::vector<std::string>{"--job_store=" + uri, "--server_id=" + id, "--torch_threads=1",
                                 "--training_jobs=1", "--training_nice=0"},
        (root / (id + ".port")).string()));
    if (servers.back()->port() == 0) {
      std::fprintf(stderr, "server %s did not start (log %s)\n", id.c_str(),
                   (root / (id + ".log")).c_str());
      return 1;
    }
  }
  v1::SubmitTrainingRequest request = don::server::testing::TinyTraining(scenes, steps, steps);
  request.mutable_overrides()->set_pairs_per_step(pairs);
  const v1::Job one = RunJob(servers[0]->Channel(), request);
  request.set_world_size(2);
  const v1::Job two = RunJob(servers[0]->Channel(), request);
  if (one.state() != v1::JOB_STATE_SUCCEEDED || two.state() != v1::JOB_STATE_SUCCEEDED) {
    std::fprintf(stderr, "a job failed:\n%s\n%s\n", one.DebugString().c_str(),
                 two.DebugString().c_str());
    return 1;
  }
  const double one_rate = one.training().progress().steps_per_second();
  const double two_rate = two.training().progress().steps_per_second();
  std::string placement;
  for (const v1::TrainingRank& rank : two.training().ranks()) {
    placement += (placement.empty() ? "" : ",") + rank.server().substr(0, rank.server().find('/'));
  }
  std::printf(
      "RESULT steps=%d pairs_per_rank=%d one_rank_steps_per_s=%.3f two_ranks_steps_per_s=%.3f "
      "one_rank_pairs_per_s=%.3f two_ranks_pairs_per_s=%.3f pairs_speedup=%.2f "
      "two_ranks_servers=%s\n",
      steps, pairs, one_rate, two_rate, one_rate * pairs, two_rate * 2 * pairs,
      two_rate * 2 / one_rate, placement.c_str());
  servers.clear();
  fs::remove_all(root);
  return 0;
}

}  // namespace

int main(int argc, char** argv) { return Main(argc, argv); }
