// Data-parallel training jobs across servers (SubmitTrainingRequest.world_size, server/
// training_runner.h): two real don_server processes on loopback share one PostgreSQL database
// (tests/server/postgres_process.h; skipped when its binaries are missing) and one data root,
// each with one training worker and one LibTorch thread, training the fixture's tiny network on
// 64x48 scenes (tests/server/training_fixture.h), so each job takes seconds.

#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iostream>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "gtest/gtest.h"
#include "proto/don/v1/jobs.grpc.pb.h"
#include "proto/don/v1/models.grpc.pb.h"
#include "proto/don/v1/training.grpc.pb.h"
#include "server/postgres_db.h"
#include "server/training_runner.h"
#include "tests/server/postgres_fixture.h"
#include "tests/server/server_process.h"
#include "tests/server/training_fixture.h"

namespace don::server {
namespace {
namespace fs = std::filesystem;
using std::chrono::milliseconds;
using std::chrono::seconds;

class PostgresTrainingTest : public testing::PostgresTest {
 protected:
  void SetUp() override {
    SetUpDatabase("dp_");
    if (IsSkipped() || HasFatalFailure()) return;
    root_ = fs::temp_directory_path() /
            ("don_pg_training_" + std::to_string(getpid()) + "_" + database_);
    fs::remove_all(root_);
    // The scenes in the shared registry (PostgreSQL) and the shared data root, before any
    // server starts.
    auto db = PostgresDb::Open(Uri());
    ASSERT_TRUE(db.ok()) << db.status();
    scenes_ = testing::ImportProcessedScenesInto(db->get(), data_dir(), 2);
    ASSERT_EQ(scenes_.size(), 2u);
  }
  void TearDown() override {
    servers_[0].reset();
    servers_[1].reset();
    if (root_.empty()) return;
    if (HasFailure()) {
      // The servers' logs say what each rank did.
      for (int server : {0, 1}) {
        std::ifstream log(root_ / (ServerId(server) + ".log"));
        std::cerr << "---- server " << ServerId(server) << " log ----\n" << log.rdbuf() << "\n";
      }
    }
    fs::remove_all(root_);
  }

  fs::path data_dir() const { return root_ / "data"; }
  static std::string ServerId(int index) { return index == 0 ? "a" : "b"; }

  // Server `index` ("a" or "b") on the shared data root and database.
  void StartServer(int index) {
    servers_[index] = std::make_unique<testing::ServerProcess>(
        data_dir(), root_ / (ServerId(index) + ".log"),
        std::vector<std::string>{"--job_store=" + Uri(), "--server_id=" + ServerId(index),
                                 "--job_lease_s=5", "--torch_threads=1", "--training_jobs=1",
                                 "--training_nice=0"},
        (root_ / (ServerId(index) + ".port")).string());
    ASSERT_GT(servers_[index]->port(), 0) << "server " << ServerId(index) << " did not start";
    channels_[index] = servers_[index]->Channel();
  }

  // The index of the server whose claims carry `owner` ("a/..." or "b/..."), or -1.
  static int ServerOf(const std::string& owner) {
    if (owner.rfind("a/", 0) == 0) return 0;
    if (owner.rfind("b/", 0) == 0) return 1;
    return -1;
  }

  v1::Job Submit(int server, const v1::SubmitTrainingRequest& request) {
    auto stub = v1::TrainingService::NewStub(channels_[server]);
    grpc::ClientContext context;
    v1::Job job;
    const grpc::Status status = stub->SubmitTraining(&context, request, &job);
    EXPECT_TRUE(status.ok()) << status.error_message();
    return job;
  }
  // Any server answers for every job (one queue).
  v1::Job GetJob(const std::string& name) {
    for (int server : {0, 1}) {
      if (!servers_[server] || servers_[server]->pid() < 0) continue;
      auto stub = v1::JobService::NewStub(channels_[server]);
      grpc::ClientContext context;
      context.set_deadline(std::chrono::system_clock::now() + seconds(10));
      v1::GetJobRequest request;
      request.set_name(name);
      v1::Job job;
      if (stub->GetJob(&context, request, &job).ok()) return job;
    }
    ADD_FAILURE() << "no server answers for " << name;
    return {};
  }
  std::vector<v1::Job> RankJobs(int server) {
    auto stub = v1::JobService::NewStub(channels_[server]);
    grpc::ClientContext context;
    v1::ListJobsRequest request;
    request.set_page_size(100);
    v1::ListJobsResponse response;
    EXPECT_TRUE(stub->ListJobs(&context, request, &response).ok());
    std::vector<v1::Job> ranks;
    for (const v1::Job& job : response.jobs()) {
      if (job.type() == v1::JOB_TYPE_TRAINING_RANK) ranks.push_back(job);
    }
    return ranks;
  }
  std::vector<v1::Model> Models(int server) {
    auto stub = v1::ModelService::NewStub(channels_[server]);
    grpc::ClientContext context;
    v1::ListModelsResponse response;
    EXPECT_TRUE(stub->ListModels(&context, {}, &response).ok());
    return {response.models().begin(), response.models().end()};
  }

  static bool Terminal(const v1::Job& job) { return job.state() >= v1::JOB_STATE_SUCCEEDED; }
  // Polls job `name` until `done` or `limit` passes (then a failure naming the job).
  v1::Job WaitFor(const std::string& name, const std::function<bool(const v1::Job&)>& done,
                  std::chrono::seconds limit) {
    const auto deadline = std::chrono::steady_clock::now() + limit;
    v1::Job job;
    while (std::chrono::steady_clock::now() < deadline) {
      job = GetJob(name);
      if (done(job)) return job;
      std::this_thread::sleep_for(milliseconds(50));
    }
    ADD_FAILURE() << "timed out after " << limit.count() << " s waiting on " << name << ": "
                  << job.DebugString();
    return job;
  }

  // A tiny two-rank training of `steps` steps, checkpointing every `checkpoint_every`.
  v1::SubmitTrainingRequest TwoRanks(int steps, int checkpoint_every) const {
    v1::SubmitTrainingRequest request = testing::TinyTraining(scenes_, steps, checkpoint_every);
    request.set_world_size(2);
    request.set_collective_timeout_s(30);
    request.set_model_name("dp");
    return request;
  }

  // Data rows of the model's training log (one per step that the model's training took).
  int LogRows(const std::string& model) const {
    std::ifstream in(data_dir() / "models" / model.substr(std::string("models/").size()) /
                     "training_log.csv");
    int rows = -1;  // the header
    for (std::string line; std::getline(in, line);) rows += line.empty() ? 0 : 1;
    return rows;
  }

  fs::path root_;
  std::vector<std::string> scenes_;
  std::unique_ptr<testing::ServerProcess> servers_[2];
  std::shared_ptr<grpc::Channel> channels_[2];
};

TEST_F(PostgresTrainingTest, TwoRankJobRunsOneRankOnEachServerAndRegistersOneModel) {
  StartServer(0);
  StartServer(1);
  ASSERT_FALSE(HasFatalFailure());
  constexpr int kSteps = 12;
  const v1::Job submitted = Submit(0, TwoRanks(kSteps, 4));
  ASSERT_FALSE(submitted.name().empty());
  const v1::Job done = WaitFor(submitted.name(), Terminal, seconds(300));
  ASSERT_EQ(done.state(), v1::JOB_STATE_SUCCEEDED) << done.DebugString();
  const v1::TrainingResult& t = done.training();
  EXPECT_EQ(t.steps(), kSteps);
  EXPECT_EQ(t.world_size(), 2);
  EXPECT_EQ(t.rank_restarts(), 0);
  EXPECT_EQ(t.resumed_from_step(), 0);
  ASSERT_EQ(t.ranks_size(), 2);
  EXPECT_EQ(t.ranks(0).job(), done.name());
  // One rank on each server: each server has one training worker.
  const int rank0_server = ServerOf(t.ranks(0).server());
  const int rank1_server = ServerOf(t.ranks(1).server());
  ASSERT_NE(rank0_server, -1) << t.DebugString();
  ASSERT_NE(rank1_server, -1) << t.DebugString();
  EXPECT_NE(rank0_server, rank1_server) << t.DebugString();

  // Exactly one rank job, which trained every step as rank 1 of this job.
  const std::vector<v1::Job> ranks = RankJobs(1);
  ASSERT_EQ(ranks.size(), 1u);
  EXPECT_EQ(ranks[0].name(), t.ranks(1).job());
  EXPECT_EQ(ranks[0].state(), v1::JOB_STATE_SUCCEEDED) << ranks[0].DebugString();
  EXPECT_EQ(ranks[0].training().training_job(), done.name());
  EXPECT_EQ(ranks[0].training().rank(), 1);
  EXPECT_EQ(ranks[0].training().steps(), kSteps);
  EXPECT_TRUE(ranks[0].training().model().empty());

  // One model, registered once (rank 0 alone writes), seen by both servers.
  for (int server : {0, 1}) {
    const std::vector<v1::Model> models = Models(server);
    ASSERT_EQ(models.size(), 1u) << "server " << ServerId(server);
    EXPECT_EQ(models[0].name(), t.model());
    EXPECT_EQ(models[0].model_name(), "dp");
    EXPECT_EQ(models[0].version(), 1);
  }
  EXPECT_EQ(LogRows(t.model()), kSteps);
}

TEST_F(PostgresTrainingTest, KilledRankServerMakesTheJobResumeFromItsCheckpointWithNewRanks) {
  StartServer(0);
  StartServer(1);
  ASSERT_FALSE(HasFatalFailure());
  constexpr int kSteps = 40, kCheckpointEvery = 4;
  const v1::Job submitted = Submit(0, TwoRanks(kSteps, kCheckpointEvery));
  ASSERT_FALSE(submitted.name().empty());
  // Past a checkpoint, with rank 1 placed.
  const v1::Job running = WaitFor(
      submitted.name(),
      [](const v1::Job& job) {
        return Terminal(job) ||
               (job.training().progress().step() >= 2 * kCheckpointEvery + 1 &&
                job.training().ranks_size() == 2 && !job.training().ranks(1).server().empty());
      },
      seconds(300));
  ASSERT_EQ(running.state(), v1::JOB_STATE_RUNNING) << running.DebugString();
  ASSERT_LT(running.training().progress().step(), kSteps - 8) << "make the training longer";
  const int victim = ServerOf(running.training().ranks(1).server());
  ASSERT_NE(victim, -1) << running.DebugString();
  ASSERT_NE(victim, ServerOf(running.training().ranks(0).server()));
  const std::string first_rank_job = running.training().ranks(1).job();
  const int killed_at = running.training().progress().step();
  EXPECT_EQ(servers_[victim]->Signal(SIGKILL), -SIGKILL);
  const auto killed = std::chrono::steady_clock::now();

  // Rank 0 notices, ends that rank job and queues a new one; the restarted server claims it.
  StartServer(victim);
  ASSERT_FALSE(HasFatalFailure());
  const v1::Job done = WaitFor(submitted.name(), Terminal, seconds(300));
  const double seconds_after_kill =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - killed).count();
  ASSERT_EQ(done.state(), v1::JOB_STATE_SUCCEEDED) << done.DebugString();
  const v1::TrainingResult& t = done.training();
  EXPECT_EQ(t.steps(), kSteps);
  EXPECT_EQ(t.rank_restarts(), 1);
  // Resumed from the last checkpoint before the kill (not from the start).
  EXPECT_GE(t.resumed_from_step(), kCheckpointEvery);
  EXPECT_LE(t.resumed_from_step(), killed_at);
  EXPECT_EQ(t.resumed_from_step() % kCheckpointEvery, 0);
  ASSERT_EQ(t.ranks_size(), 2);
  EXPECT_NE(t.ranks(1).job(), first_rank_job);
  EXPECT_EQ(ServerOf(t.ranks(1).server()), victim) << "the restarted server runs the new rank";
  std::cerr << "killed rank 1 at step " << killed_at << "; resumed from step "
            << t.resumed_from_step() << "; succeeded " << seconds_after_kill
            << " s after the kill\n";

  // The killed rank's job ended without succeeding; the new one succeeded: one rank 1 ran to
  // completion.
  const std::vector<v1::Job> ranks = RankJobs(victim);
  ASSERT_EQ(ranks.size(), 2u);
  int succeeded = 0;
  for (const v1::Job& rank : ranks) {
    if (rank.name() == first_rank_job) {
      EXPECT_TRUE(rank.state() == v1::JOB_STATE_CANCELLED ||
                  rank.state() == v1::JOB_STATE_INTERRUPTED || rank.state() == v1::JOB_STATE_FAILED)
          << rank.DebugString();
    } else {
      EXPECT_EQ(rank.state(), v1::JOB_STATE_SUCCEEDED) << rank.DebugString();
      EXPECT_EQ(rank.training().resumed_from_step(), t.resumed_from_step());
    }
    succeeded += rank.state() == v1::JOB_STATE_SUCCEEDED ? 1 : 0;
  }
  EXPECT_EQ(succeeded, 1);
  // One model, one log row per step: no step was trained twice into it.
  const std::vector<v1::Model> models = Models(0);
  ASSERT_EQ(models.size(), 1u);
  EXPECT_EQ(models[0].name(), t.model());
  EXPECT_EQ(LogRows(t.model()), kSteps);
}

TEST_F(PostgresTrainingTest, KilledRankZeroServerLosesTheJobToTheOtherServerWhichResumesIt) {
  StartServer(0);
  StartServer(1);
  ASSERT_FALSE(HasFatalFailure());
  constexpr int kSteps = 40, kCheckpointEvery = 4;
  const v1::Job submitted = Submit(0, TwoRanks(kSteps, kCheckpointEvery));
  ASSERT_FALSE(submitted.name().empty());
  const v1::Job running = WaitFor(
      submitted.name(),
      [](const v1::Job& job) {
        return Terminal(job) || job.training().progress().step() >= 2 * kCheckpointEvery + 1;
      },
      seconds(300));
  ASSERT_EQ(running.state(), v1::JOB_STATE_RUNNING) << running.DebugString();
  ASSERT_LT(running.training().progress().step(), kSteps - 8) << "make the training longer";
  const int victim = ServerOf(running.training().ranks(0).server());
  ASSERT_NE(victim, -1) << running.DebugString();
  const int survivor = 1 - victim;
  const std::string first_rank_job = running.training().ranks(1).job();
  const int killed_at = running.training().progress().step();
  EXPECT_EQ(servers_[victim]->Signal(SIGKILL), -SIGKILL);

  // Rank 1 fails at its next all-reduce; once rank 0's lease (5 s) expires a server (the
  // survivor, or the restarted one if it is quicker) re-claims the training job as rank 0 and
  // queues a new rank 1, which the other claims.
  StartServer(victim);
  ASSERT_FALSE(HasFatalFailure());
  const v1::Job done = WaitFor(submitted.name(), Terminal, seconds(300));
  ASSERT_EQ(done.state(), v1::JOB_STATE_SUCCEEDED) << done.DebugString();
  const v1::TrainingResult& t = done.training();
  EXPECT_EQ(t.steps(), kSteps);
  EXPECT_GE(t.resumed_from_step(), kCheckpointEvery);
  EXPECT_LE(t.resumed_from_step(), killed_at);
  ASSERT_EQ(t.ranks_size(), 2);
  EXPECT_NE(ServerOf(t.ranks(0).server()), -1) << t.DebugString();
  EXPECT_NE(ServerOf(t.ranks(1).server()), -1) << t.DebugString();
  EXPECT_NE(ServerOf(t.ranks(0).server()), ServerOf(t.ranks(1).server())) << t.DebugString();
  EXPECT_NE(t.ranks(0).server(), running.training().ranks(0).server()) << "a new claim";
  EXPECT_NE(t.ranks(1).job(), first_rank_job);
  const std::vector<v1::Job> ranks = RankJobs(survivor);
  ASSERT_EQ(ranks.size(), 2u);
  for (const v1::Job& rank : ranks) {
    EXPECT_EQ(rank.state(),
              rank.name() == first_rank_job ? v1::JOB_STATE_FAILED : v1::JOB_STATE_SUCCEEDED)
        << rank.DebugString();
  }
  const std::vector<v1::Model> models = Models(survivor);
  ASSERT_EQ(models.size(), 1u);
  EXPECT_EQ(LogRows(t.model()), kSteps);
}

TEST_F(PostgresTrainingTest, RanksThatNoServerClaimsFailTheJobAfterItsRestartsInsteadOfHanging) {
  StartServer(0);  // alone, with one training worker: rank 0 holds it, rank 1 never starts
  ASSERT_FALSE(HasFatalFailure());
  v1::SubmitTrainingRequest request = TwoRanks(10, 5);
  request.set_collective_timeout_s(2);
  const v1::Job submitted = Submit(0, request);
  ASSERT_FALSE(submitted.name().empty());
  const auto start = std::chrono::steady_clock::now();
  const v1::Job done = WaitFor(submitted.name(), Terminal, seconds(120));
  const double seconds_taken =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  EXPECT_EQ(done.state(), v1::JOB_STATE_FAILED) << done.DebugString();
  EXPECT_EQ(done.error().code(), static_cast<int>(grpc::StatusCode::UNAVAILABLE));
  EXPECT_NE(done.error().message().find("after 3 restarts"), std::string::npos)
      << done.error().message();
  EXPECT_NE(done.error().message().find("never claimed"), std::string::npos)
      << done.error().message();
  // 4 rendezvous of 2 s each, plus loading the scenes each time.
  EXPECT_GE(seconds_taken, 4 * 2.0);
  // Every attempt's rank job was queued and then cancelled, none ran.
  const std::vector<v1::Job> ranks = RankJobs(0);
  EXPECT_EQ(ranks.size(), 1u + kMaxRankRestarts);
  for (const v1::Job& rank : ranks) {
    EXPECT_EQ(rank.state(), v1::JOB_STATE_CANCELLED) << rank.DebugString();
    EXPECT_FALSE(rank.has_start_time()) << rank.DebugString();
  }
  EXPECT_TRUE(Models(0).empty());
}

TEST_F(PostgresTrainingTest, CancellingTheTrainingJobCancelsItsRankJob) {
  StartServer(0);
  StartServer(1);
  ASSERT_FALSE(HasFatalFailure());
  const v1::Job submitted = Submit(0, TwoRanks(100000, 1000));
  ASSERT_FALSE(submitted.name().empty());
  const v1::Job running = WaitFor(
      submitted.name(),
      [](const v1::Job& job) { return Terminal(job) || job.training().progress().step() >= 2; },
      seconds(300));
  ASSERT_EQ(running.state(), v1::JOB_STATE_RUNNING) << running.DebugString();
  ASSERT_EQ(running.training().ranks_size(), 2);
  const std::string rank_job = running.training().ranks(1).job();
  // Cancelled through the server that does not run rank 0 (any server can: one queue).
  const int other = 1 - ServerOf(running.training().ranks(0).server());
  {
    auto stub = v1::TrainingService::NewStub(channels_[other]);
    grpc::ClientContext context;
    v1::CancelTrainingRequest request;
    request.set_name(submitted.name());
    v1::Job job;
    const grpc::Status status = stub->CancelTraining(&context, request, &job);
    ASSERT_TRUE(status.ok()) << status.error_message();
  }
  const v1::Job cancelled = WaitFor(submitted.name(), Terminal, seconds(60));
  EXPECT_EQ(cancelled.state(), v1::JOB_STATE_CANCELLED) << cancelled.DebugString();
  const v1::Job rank = WaitFor(rank_job, Terminal, seconds(60));
  EXPECT_EQ(rank.state(), v1::JOB_STATE_CANCELLED) << rank.DebugString();
  EXPECT_TRUE(Models(0).empty());
}

}  // namespace
}  // namespace don::server
