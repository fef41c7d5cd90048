// The shared PostgreSQL job store and the queue on it, against a real PostgreSQL server
// (tests/server/postgres_process.h; skipped when its binaries are missing): two stores or queues
// on one database stand for two servers.

#include "server/postgres_job_store.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <map>
#include <memory>
#include <mutex>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "core/common/status_macros.h"
#include "gtest/gtest.h"
#include "server/job_queue.h"
#include "server/log.h"
#include "server/server.h"
#include "tests/server/postgres_fixture.h"

namespace don::server {
namespace {
using std::chrono::milliseconds;

class PostgresJobStoreTest : public testing::PostgresTest {
 protected:
  void SetUp() override { SetUpDatabase("t_"); }

  // One store is one server's connection.
  std::unique_ptr<JobStore> NewStore() {
    PostgresJobStoreOptions options;
    options.uri = Uri();
    auto store = PostgresJobStore::Create(options);
    EXPECT_TRUE(store.ok()) << store.status();
    return store.ok() ? std::move(*store) : nullptr;
  }
};

JobRecord MakeJob(const std::string& id, const std::string& request_id,
                  const std::string& type = "test") {
  JobRecord job;
  job.id = id;
  job.type = type;
  job.request_id = request_id;
  job.params = "{\"n\":1}";
  job.create_time_ns = NowNs();
  return job;
}

JobRecord WaitTerminal(JobQueue& queue, const std::string& id, int timeout_ms = 20000) {
  for (int waited = 0; waited < timeout_ms; waited += 10) {
    auto job = queue.Get(id);
    if (job.ok() && IsTerminal(job->state)) return *job;
    std::this_thread::sleep_for(milliseconds(10));
  }
  ADD_FAILURE() << "job " << id << " did not end";
  return JobRecord{};
}

TEST_F(PostgresJobStoreTest, StoresJobsLikeTheSqliteStore) {
  auto store = NewStore();
  ASSERT_TRUE(store);
  EXPECT_TRUE(store->shared());
  bool created = false;
  auto job = store->Insert(MakeJob("a1", "req-1"), &created);
  ASSERT_TRUE(job.ok()) << job.status();
  EXPECT_TRUE(created);
  EXPECT_GT(job->sequence, 0);
  // A second server (another connection) sees it, and the same request_id returns it.
  auto other = NewStore();
  auto again = other->Insert(MakeJob("a2", "req-1"), &created);
  ASSERT_TRUE(again.ok()) << again.status();
  EXPECT_FALSE(created);
  EXPECT_EQ(again->id, "a1");
  // A duplicate id is ALREADY_EXISTS (the queue retries with a fresh one).
  EXPECT_EQ(other->Insert(MakeJob("a1", ""), &created).status().code(),
            absl::StatusCode::kAlreadyExists);
  job->state = JobState::kRunning;
  job->progress = 0.5;
  job->progress_message = "half \"quoted\" 'text'";
  ASSERT_TRUE(store->Update(*job).ok());
  auto read = other->Get("a1");
  ASSERT_TRUE(read.ok()) << read.status();
  EXPECT_EQ(read->state, JobState::kRunning);
  EXPECT_DOUBLE_EQ(read->progress, 0.5);
  EXPECT_EQ(read->progress_message, "half \"quoted\" 'text'");
  EXPECT_EQ(read->request_id, "req-1");
  EXPECT_EQ(read->params, "{\"n\":1}");
  EXPECT_EQ(other->Get("zz").status().code(), absl::StatusCode::kNotFound);
  for (const char* id : {"b1", "b2", "b3"}) ASSERT_TRUE(store->Insert(MakeJob(id, ""), &created).ok());
  auto first = store->List(std::nullopt, 0, 2);
  ASSERT_TRUE(first.ok());
  ASSERT_EQ(first->size(), 2u);
  EXPECT_EQ((*first)[0].id, "b3");
  auto rest = store->List(std::nullopt, (*first)[1].sequence, 10);
  ASSERT_EQ(rest->size(), 2u);
  EXPECT_EQ(store->List(JobState::kRunning, 0, 10)->size(), 1u);
  EXPECT_EQ(store->WithState(JobState::kQueued)->size(), 3u);
  auto counts = store->CountByTypeAndState();
  ASSERT_TRUE(counts.ok());
  ASSERT_EQ(counts->size(), 2u);
  // UpdateIfState is a compare-and-set on the state.
  JobRecord b1 = *store->Get("b1");
  b1.state = JobState::kCancelled;
  EXPECT_EQ(store->UpdateIfState(b1, JobState::kRunning).code(),
            absl::StatusCode::kFailedPrecondition);
  EXPECT_TRUE(store->UpdateIfState(b1, JobState::kQueued).ok());
}

TEST_F(PostgresJobStoreTest, TwoServersNeverClaimOneJobTwice) {
  auto seed = NewStore();
  ASSERT_TRUE(seed);
  constexpr int kJobs = 300;
  bool created;
  for (int i = 0; i < kJobs; ++i) {
    ASSERT_TRUE(seed->Insert(MakeJob("j" + std::to_string(i), ""), &created).ok());
  }
  // Four claimers (two per server process, each with its own connection) race for the jobs.
  std::mutex mutex;
  std::map<std::string, std::vector<std::string>> claimed_by;  // job -> owners
  std::vector<std::thread> claimers;
  for (int c = 0; c < 4; ++c) {
    claimers.emplace_back([&, c] {
      auto store = NewStore();
      const std::string owner = "server" + std::to_string(c % 2) + "/" + std::to_string(c);
      while (true) {
        auto job = store->Claim({"test"}, {""}, owner, int64_t{60} * 1000000000);
        ASSERT_TRUE(job.ok()) << job.status();
        if (!job->has_value()) return;
        EXPECT_EQ((*job)->owner, owner);
        EXPECT_EQ((*job)->state, JobState::kRunning);
        std::lock_guard<std::mutex> lock(mutex);
        claimed_by[(*job)->id].push_back(owner);
      }
    });
  }
  for (std::thread& claimer : claimers) claimer.join();
  EXPECT_EQ(claimed_by.size(), static_cast<size_t>(kJobs));
  for (const auto& [id, owners] : claimed_by) EXPECT_EQ(owners.size(), 1u) << id;
  auto running = seed->WithState(JobState::kRunning);
  ASSERT_TRUE(running.ok());
  EXPECT_EQ(running->size(), static_cast<size_t>(kJobs));
  for (const JobRecord& job : *running) EXPECT_EQ(job.claims, 1);
  EXPECT_TRUE(seed->WithState(JobState::kQueued)->empty());
}

TEST_F(PostgresJobStoreTest, ExpiredLeaseIsReclaimedAndTheOldOwnerIsShutOut) {
  auto dead = NewStore();
  auto alive = NewStore();
  ASSERT_TRUE(dead && alive);
  bool created;
  ASSERT_TRUE(dead->Insert(MakeJob("t1", "", "train"), &created).ok());
  auto claimed = dead->Claim({"train"}, {""}, "dead/1", int64_t{200} * 1000000);
  ASSERT_TRUE(claimed.ok() && claimed->has_value());
  EXPECT_TRUE(alive->ExpiredLeases()->empty());  // the lease still holds
  EXPECT_TRUE(dead->Renew("t1", "dead/1", int64_t{200} * 1000000).ok());
  std::this_thread::sleep_for(milliseconds(400));  // no heartbeat: the server died
  auto expired = alive->ExpiredLeases();
  ASSERT_TRUE(expired.ok());
  ASSERT_EQ(expired->size(), 1u);
  JobRecord requeued = (*expired)[0];
  EXPECT_EQ(requeued.owner, "dead/1");
  requeued.state = JobState::kQueued;
  ASSERT_TRUE(alive->UpdateExpired(requeued).ok());
  EXPECT_EQ(alive->UpdateExpired(requeued).code(), absl::StatusCode::kAborted);  // once only
  auto reclaimed = alive->Claim({"train"}, {""}, "alive/1", int64_t{60} * 1000000000);
  ASSERT_TRUE(reclaimed.ok() && reclaimed->has_value());
  EXPECT_EQ((*reclaimed)->claims, 2);
  // The old owner's late heartbeat, progress and finish change nothing.
  const absl::Status renewed = dead->Renew("t1", "dead/1", int64_t{200} * 1000000);
  EXPECT_EQ(renewed.code(), absl::StatusCode::kAborted);
  EXPECT_NE(renewed.message().find("alive/1"), std::string::npos) << renewed;
  JobRecord late = **claimed;
  late.state = JobState::kSucceeded;
  late.progress = 1;
  EXPECT_EQ(dead->UpdateClaimed(late, "dead/1").code(), absl::StatusCode::kAborted);
  const JobRecord now = *alive->Get("t1");
  EXPECT_EQ(now.state, JobState::kRunning);
  EXPECT_EQ(now.owner, "alive/1");
  EXPECT_LT(now.progress, 1);
}

// Two queues on one database are two servers.
class TwoServers {
 public:
  struct Options {
    int lease_ms = 1000;
    std::string robot_a = "robot:a", robot_b = "robot:b";
  };
  TwoServers(std::unique_ptr<JobStore> a, std::unique_ptr<JobStore> b, const Options& options)
      : store_a(std::move(a)), store_b(std::move(b)) {
    QueueOptions qa, qb;
    qa.owner = "a/1";
    qb.owner = "b/1";
    qa.robot_route = options.robot_a;
    qb.robot_route = options.robot_b;
    qa.lease_ms = qb.lease_ms = options.lease_ms;
    qa.poll_ms = qb.poll_ms = 50;
    auto lanes = std::map<std::string, int>{{"robot", 1}, {"processing", 1}};
    queue_a = std::move(*JobQueue::Create(store_a.get(), lanes, qa));
    queue_b = std::move(*JobQueue::Create(store_b.get(), lanes, qb));
  }
  std::unique_ptr<JobStore> store_a, store_b;
  std::unique_ptr<JobQueue> queue_a, queue_b;
};

TEST_F(PostgresJobStoreTest, RobotJobsRunOnTheirServerOtherJobsAnywhere) {
  TwoServers servers(NewStore(), NewStore(), {});
  std::mutex mutex;
  std::map<std::string, std::string> ran_on;  // job id -> queue
  for (auto [queue, name] : {std::pair{servers.queue_a.get(), "a"},
                             std::pair{servers.queue_b.get(), "b"}}) {
    JobTypeOptions robot;
    robot.lane = "robot";
    robot.needs_robot = true;
    JobTypeOptions processing;
    processing.lane = "processing";
    processing.interrupt_on_restart = false;
    auto record = [&, name = std::string(name)](JobContext& context) {
      std::this_thread::sleep_for(milliseconds(20));
      std::lock_guard<std::mutex> lock(mutex);
      ran_on[context.id()] = name;
      return absl::OkStatus();
    };
    ASSERT_TRUE(queue->RegisterType("collect", robot, record).ok());
    ASSERT_TRUE(queue->RegisterType("process", processing, record).ok());
  }
  // Submitted before either server runs: robot jobs must wait for their own server.
  std::vector<std::string> robot_a, robot_b, any;
  for (int i = 0; i < 4; ++i) {
    robot_a.push_back(servers.queue_a->Submit("collect", "", "{}")->id);
    robot_b.push_back(servers.queue_b->Submit("collect", "", "{}")->id);
    any.push_back(servers.queue_a->Submit("process", "", "{}")->id);
  }
  EXPECT_EQ(servers.store_a->Get(robot_a[0])->route, "robot:a");
  EXPECT_EQ(servers.store_a->Get(any[0])->route, "");
  ASSERT_TRUE(servers.queue_b->Start().ok());
  for (const std::string& id : robot_b) {
    EXPECT_EQ(WaitTerminal(*servers.queue_b, id).state, JobState::kSucceeded);
  }
  for (const std::string& id : any) {
    EXPECT_EQ(WaitTerminal(*servers.queue_b, id).state, JobState::kSucceeded);
  }
  // Server b ran everything it could, and none of a's robot jobs.
  for (const std::string& id : robot_a) {
    EXPECT_EQ(servers.queue_b->Get(id)->state, JobState::kQueued);
  }
  ASSERT_TRUE(servers.queue_a->Start().ok());
  for (const std::string& id : robot_a) {
    EXPECT_EQ(WaitTerminal(*servers.queue_a, id).state, JobState::kSucceeded);
  }
  std::lock_guard<std::mutex> lock(mutex);
  for (const std::string& id : robot_a) EXPECT_EQ(ran_on[id], "a");
  for (const std::string& id : robot_b) EXPECT_EQ(ran_on[id], "b");
  for (const std::string& id : any) EXPECT_EQ(ran_on[id], "b");
}

TEST_F(PostgresJobStoreTest, ADeadServersJobIsReclaimedAndResumedAfterItsLease) {
  auto dead = NewStore();
  ASSERT_TRUE(dead);
  QueueOptions options;
  options.owner = "alive/1";
  options.lease_ms = 600;
  options.poll_ms = 50;
  auto store = NewStore();
  auto queue = JobQueue::Create(store.get(), {{"processing", 1}, {"robot", 1}}, options);
  ASSERT_TRUE(queue.ok());
  std::atomic<int> resumed_from{-1};
  JobTypeOptions resumable;
  resumable.lane = "processing";
  resumable.interrupt_on_restart = false;
  ASSERT_TRUE((*queue)
                  ->RegisterType("train", resumable,
                                 [&](JobContext& context) {
                                   // The checkpoint the dead server left: its last result.
                                   auto job = (*queue)->Get(context.id());
                                   resumed_from = job.ok() && !job->result.empty()
                                                      ? std::stoi(job->result)
                                                      : 0;
                                   EXPECT_TRUE(context.SetResult("10").ok());
                                   return absl::OkStatus();
                                 })
                  .ok());
  JobTypeOptions robot;
  robot.lane = "robot";
  robot.needs_robot = true;
  ASSERT_TRUE((*queue)->RegisterType("collect", robot, [](JobContext&) {
                        return absl::OkStatus();
                      }).ok());
  // A server claims a training job and a robot job, records a checkpoint, then dies.
  bool created;
  ASSERT_TRUE(dead->Insert(MakeJob("t1", "", "train"), &created).ok());
  JobRecord robot_job = MakeJob("r1", "", "collect");
  robot_job.route = "robot:dead";
  ASSERT_TRUE(dead->Insert(robot_job, &created).ok());
  auto training = dead->Claim({"train"}, {""}, "dead/1", int64_t{300} * 1000000);
  auto collecting = dead->Claim({"collect"}, {"robot:dead"}, "dead/1", int64_t{300} * 1000000);
  ASSERT_TRUE(training.ok() && training->has_value() && collecting.ok() &&
              collecting->has_value());
  JobRecord checkpoint = **training;
  checkpoint.result = "4";
  ASSERT_TRUE(dead->UpdateClaimed(checkpoint, "dead/1").ok());
  const auto start = std::chrono::steady_clock::now();
  ASSERT_TRUE((*queue)->Start().ok());
  const JobRecord trained = WaitTerminal(**queue, "t1");
  const double reclaim_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  EXPECT_EQ(trained.state, JobState::kSucceeded);
  EXPECT_EQ(trained.owner, "alive/1");
  EXPECT_EQ(trained.claims, 2);
  EXPECT_EQ(resumed_from.load(), 4);
  EXPECT_EQ(trained.result, "10");
  EXPECT_LT(reclaim_s, 5.0);
  // Robot work is never resumed, on any server (as after a restart with SQLite).
  const JobRecord interrupted = WaitTerminal(**queue, "r1");
  EXPECT_EQ(interrupted.state, JobState::kInterrupted);
  EXPECT_NE(interrupted.error_message.find("not resumed"), std::string::npos);
  // The dead server's late finish does not overwrite the new owner's result.
  JobRecord late = **training;
  late.state = JobState::kFailed;
  EXPECT_EQ(dead->UpdateClaimed(late, "dead/1").code(), absl::StatusCode::kAborted);
  EXPECT_EQ(store->Get("t1")->state, JobState::kSucceeded);
}

TEST_F(PostgresJobStoreTest, CancelFromAnotherServerStaysCancelled) {
  TwoServers servers(NewStore(), NewStore(), {});
  std::atomic<bool> started{false}, stopped{false};
  std::atomic<bool> kept_checkpoint{false};
  for (JobQueue* queue : {servers.queue_a.get(), servers.queue_b.get()}) {
    JobTypeOptions resumable;
    resumable.lane = "processing";
    resumable.interrupt_on_restart = false;
    ASSERT_TRUE(queue
                    ->RegisterType("train", resumable,
                                   [&](JobContext& context) -> absl::Status {
                                     started = true;
                                     for (int step = 0;; ++step) {
                                       absl::Status status = context.ReportProgress(0.001 * step,
                                                                                    "step");
                                       if (!status.ok()) {
                                         stopped = true;
                                         kept_checkpoint = context.shutdown_requested();
                                         return status;
                                       }
                                       std::this_thread::sleep_for(milliseconds(10));
                                     }
                                   })
                    .ok());
  }
  ASSERT_TRUE(servers.queue_a->Start().ok());
  auto job = servers.queue_a->Submit("train", "", "{}");
  ASSERT_TRUE(job.ok());
  while (!started) std::this_thread::sleep_for(milliseconds(5));
  // Server b did not run it; cancelling there records CANCELLED at once.
  auto cancelled = servers.queue_b->Cancel(job->id);
  ASSERT_TRUE(cancelled.ok()) << cancelled.status();
  EXPECT_EQ(cancelled->state, JobState::kCancelled);
  for (int i = 0; i < 500 && !stopped; ++i) std::this_thread::sleep_for(milliseconds(10));
  EXPECT_TRUE(stopped);
  EXPECT_FALSE(kept_checkpoint);  // a cancel, not a hand-over: the job discards its work
  std::this_thread::sleep_for(milliseconds(200));
  const JobRecord after = *servers.queue_a->Get(job->id);
  EXPECT_EQ(after.state, JobState::kCancelled);
  EXPECT_NE(after.error_message.find("a/1"), std::string::npos) << after.error_message;
  EXPECT_EQ(servers.queue_b->Cancel(job->id)->state, JobState::kCancelled);  // idempotent
  // Neither server runs it again (it is not QUEUED), even once b starts.
  ASSERT_TRUE(servers.queue_b->Start().ok());
  started = false;
  std::this_thread::sleep_for(milliseconds(300));
  EXPECT_FALSE(started);
  EXPECT_EQ(servers.queue_b->Get(job->id)->state, JobState::kCancelled);
}

TEST_F(PostgresJobStoreTest, ShutdownHandsRunningResumableJobsToTheOtherServer) {
  TwoServers servers(NewStore(), NewStore(), {});
  std::atomic<int> runs{0};
  std::atomic<bool> a_running{false};
  for (auto [queue, on_a] : {std::pair{servers.queue_a.get(), true},
                             std::pair{servers.queue_b.get(), false}}) {
    JobTypeOptions resumable;
    resumable.lane = "processing";
    resumable.interrupt_on_restart = false;
    ASSERT_TRUE(queue
                    ->RegisterType("train", resumable,
                                   [&, on_a = on_a](JobContext& context) -> absl::Status {
                                     ++runs;
                                     if (!on_a) return absl::OkStatus();
                                     a_running = true;
                                     while (true) {
                                       DON_RETURN_IF_ERROR(context.ReportProgress(0.5, "a"));
                                       std::this_thread::sleep_for(milliseconds(10));
                                     }
                                   })
                    .ok());
  }
  ASSERT_TRUE(servers.queue_a->Start().ok());
  auto job = servers.queue_a->Submit("train", "", "{}");
  while (!a_running) std::this_thread::sleep_for(milliseconds(5));
  ASSERT_TRUE(servers.queue_b->Start().ok());
  servers.queue_a->Shutdown();  // QUEUED again at once, not after the lease
  const JobRecord done = WaitTerminal(*servers.queue_b, job->id, 3000);
  EXPECT_EQ(done.state, JobState::kSucceeded);
  EXPECT_EQ(done.owner, "b/1");
  EXPECT_EQ(done.claims, 2);
  EXPECT_EQ(runs.load(), 2);
}

TEST(PostgresJobStoreServerTest, AnUnreachableJobStoreFailsTheStart) {
  SetLoggingEnabled(false);
  ServerOptions options;
  options.data_dir = std::filesystem::temp_directory_path() /
                     ("don_pg_unreachable_" + std::to_string(getpid()));
  options.address = "127.0.0.1:0";
  options.camera_scale = 0.25;
  options.job_store = "postgresql://don:secret@127.0.0.1:1/don?connect_timeout=2";
  auto server = DonServer::Start(options);
  ASSERT_FALSE(server.ok());
  EXPECT_EQ(server.status().code(), absl::StatusCode::kUnavailable) << server.status();
  EXPECT_EQ(server.status().message().find("secret"), std::string::npos) << server.status();
  options.job_store = "mysql://x";
  EXPECT_EQ(DonServer::Start(options).status().code(), absl::StatusCode::kInvalidArgument);
  std::filesystem::remove_all(options.data_dir);
}

}  // namespace
}  // namespace don::server
