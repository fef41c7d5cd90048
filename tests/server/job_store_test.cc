// The SQLite job store and the queue's state machine, without gRPC.

#include "server/job_store.h"

#include <unistd.h>

#include <atomic>
#include <chrono>
#include <filesystem>
#include <mutex>
#include <thread>

#include "gtest/gtest.h"
#include "server/job_queue.h"
#include "server/log.h"
#include "server/pagination.h"
#include "server/resource_names.h"

namespace don::server {
namespace {
namespace fs = std::filesystem;

class JobStoreTest : public ::testing::Test {
 protected:
  void SetUp() override {
    SetLoggingEnabled(false);
    dir_ = fs::temp_directory_path() /
           ("don_job_store_" + std::to_string(getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  fs::path dir_;
};

JobRecord MakeJob(const std::string& id, const std::string& request_id) {
  JobRecord job;
  job.id = id;
  job.type = "test";
  job.request_id = request_id;
  job.params = "{\"n\":1}";
  job.create_time_ns = NowNs();
  return job;
}

TEST_F(JobStoreTest, UsesWalAndPersistsAcrossReopen) {
  {
    auto db = SqliteDb::Open(dir_ / "don.db");
    ASSERT_TRUE(db.ok()) << db.status();
    auto mode = (*db)->Query("PRAGMA journal_mode");
    ASSERT_TRUE(mode.ok());
    EXPECT_EQ(SqlText((*mode)[0][0]), "wal");
    auto store = JobStore::Create(db->get());
    ASSERT_TRUE(store.ok());
    bool created = false;
    auto job = (*store)->Insert(MakeJob("a1", "req-1"), &created);
    ASSERT_TRUE(job.ok()) << job.status();
    EXPECT_TRUE(created);
    job->state = JobState::kRunning;
    job->progress = 0.5;
    job->progress_message = "half";
    ASSERT_TRUE((*store)->Update(*job).ok());
  }
  auto db = SqliteDb::Open(dir_ / "don.db");
  ASSERT_TRUE(db.ok());
  auto store = JobStore::Create(db->get());
  ASSERT_TRUE(store.ok());
  auto job = (*store)->Get("a1");
  ASSERT_TRUE(job.ok()) << job.status();
  EXPECT_EQ(job->state, JobState::kRunning);
  EXPECT_DOUBLE_EQ(job->progress, 0.5);
  EXPECT_EQ(job->progress_message, "half");
  EXPECT_EQ(job->request_id, "req-1");
  EXPECT_EQ(job->params, "{\"n\":1}");
}

TEST_F(JobStoreTest, SameRequestIdReturnsTheFirstJob) {
  auto db = SqliteDb::Open(dir_ / "don.db");
  auto store = JobStore::Create(db->get());
  bool created = false;
  ASSERT_TRUE((*store)->Insert(MakeJob("a1", "req-1"), &created).ok());
  auto again = (*store)->Insert(MakeJob("a2", "req-1"), &created);
  ASSERT_TRUE(again.ok());
  EXPECT_FALSE(created);
  EXPECT_EQ(again->id, "a1");
  // Jobs without a request_id never collide.
  ASSERT_TRUE((*store)->Insert(MakeJob("b1", ""), &created).ok());
  EXPECT_TRUE(created);
  ASSERT_TRUE((*store)->Insert(MakeJob("b2", ""), &created).ok());
  EXPECT_TRUE(created);
  EXPECT_EQ((*store)->List(std::nullopt, 0, 10)->size(), 3u);
  EXPECT_EQ((*store)->Get("zz").status().code(), absl::StatusCode::kNotFound);
}

TEST_F(JobStoreTest, ListPagesNewestFirst) {
  auto db = SqliteDb::Open(dir_ / "don.db");
  auto store = JobStore::Create(db->get());
  bool created;
  for (const char* id : {"j1", "j2", "j3"})
    ASSERT_TRUE((*store)->Insert(MakeJob(id, ""), &created).ok());
  auto first = (*store)->List(std::nullopt, 0, 2);
  ASSERT_EQ(first->size(), 2u);
  EXPECT_EQ((*first)[0].id, "j3");
  EXPECT_EQ((*first)[1].id, "j2");
  auto rest = (*store)->List(std::nullopt, (*first)[1].sequence, 2);
  ASSERT_EQ(rest->size(), 1u);
  EXPECT_EQ((*rest)[0].id, "j1");
  auto page = ParsePageRequest(2, NextPageToken((*first)[1].sequence));
  ASSERT_TRUE(page.ok());
  EXPECT_EQ(page->before_sequence, (*first)[1].sequence);
  EXPECT_EQ(ParsePageRequest(0, "garbage").status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(ParsePageRequest(-1, "").status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(ParsePageRequest(5000, "")->limit, kMaxPageSize);
}

TEST(ResourceNamesTest, IdsCannotEscapeAFolder) {
  EXPECT_TRUE(ValidateId("0123abcd", "name").ok());
  EXPECT_TRUE(ValidateId("scene_01-a", "name").ok());
  for (const char* bad : {"", "..", ".", "a/b", "../x", "A", "-a", "a b", "a\\b", "a.b"}) {
    EXPECT_EQ(ValidateId(bad, "name").code(), absl::StatusCode::kInvalidArgument) << bad;
  }
  EXPECT_EQ(ValidateId(std::string(65, 'a'), "name").code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(*ParseName("jobs/abc", "jobs", "name"), "abc");
  const absl::Status wrong = ParseName("scenes/abc", "jobs", "name").status();
  EXPECT_EQ(wrong.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(wrong.message().find("name"), std::string::npos) << wrong;
  EXPECT_EQ(ParseName("jobs/../../etc", "jobs", "name").status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_NE(NewId(), NewId());
  EXPECT_TRUE(ValidateId(NewId(), "id").ok());
}

// The ranks of a data-parallel training job (claim_first) go before older training jobs.
TEST_F(JobStoreTest, AnIdleWorkerClaimsClaimFirstTypesBeforeOlderJobsOfItsLane) {
  auto db = SqliteDb::Open(dir_ / "don.db");
  ASSERT_TRUE(db.ok());
  auto store = JobStore::Create(db->get());
  ASSERT_TRUE(store.ok());
  auto queue = JobQueue::Create(store->get(), {{"training", 1}});
  ASSERT_TRUE(queue.ok());
  std::mutex mutex;
  std::vector<std::string> order;
  const auto record = [&](JobContext& context) {
    std::lock_guard<std::mutex> lock(mutex);
    order.push_back(context.params());
    return absl::OkStatus();
  };
  JobTypeOptions training;
  training.lane = "training";
  JobTypeOptions rank = training;
  rank.claim_first = true;
  ASSERT_TRUE((*queue)->RegisterType("train", training, record).ok());
  ASSERT_TRUE((*queue)->RegisterType("rank", rank, record).ok());
  std::vector<std::string> ids;
  for (const auto& [type, params] : std::vector<std::pair<std::string, std::string>>{
           {"train", "t1"}, {"train", "t2"}, {"rank", "r1"}}) {
    auto job = (*queue)->Submit(type, "", params);
    ASSERT_TRUE(job.ok()) << job.status();
    ids.push_back(job->id);
  }
  ASSERT_TRUE((*queue)->Start().ok());
  for (const std::string& id : ids) {
    for (int i = 0; i < 500; ++i) {
      auto job = (*queue)->Get(id);
      if (job.ok() && IsTerminal(job->state)) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
  }
  (*queue)->Shutdown();
  std::lock_guard<std::mutex> lock(mutex);
  EXPECT_EQ(order, (std::vector<std::string>{"r1", "t1", "t2"}));
}

// The queue with a job type whose handler counts steps until told to stop.
TEST_F(JobStoreTest, QueueRunsCancelsAndRecoversJobs) {
  auto db = SqliteDb::Open(dir_ / "don.db");
  auto store = JobStore::Create(db->get());
  std::string running_id;
  {
    auto queue = JobQueue::Create(store->get(), {{"robot", 1}});
    ASSERT_TRUE(queue.ok());
    std::atomic<bool> started{false};
    JobTypeOptions options;
    options.lane = "robot";
    ASSERT_TRUE((*queue)
                    ->RegisterType("test", options,
                                   [&](JobContext& context) -> absl::Status {
                                     if (context.params() == "quick") return absl::OkStatus();
                                     if (context.params() == "fail") {
                                       return absl::FailedPreconditionError("robot e-stopped");
                                     }
                                     started = true;
                                     for (int step = 0;; ++step) {
                                       absl::Status status =
                                           context.ReportProgress(0.01 * (step % 100), "step");
                                       if (!status.ok()) return status;
                                       std::this_thread::sleep_for(std::chrono::milliseconds(5));
                                     }
                                   })
                    .ok());
    ASSERT_TRUE((*queue)->Start().ok());
    auto wait_terminal = [&](const std::string& id) {
      for (int i = 0; i < 500; ++i) {
        auto job = (*queue)->Get(id);
        if (job.ok() && IsTerminal(job->state)) return *job;
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
      }
      ADD_FAILURE() << "job " << id << " did not finish";
      return JobRecord{};
    };
    auto quick = (*queue)->Submit("test", "", "quick");
    ASSERT_TRUE(quick.ok());
    EXPECT_EQ(wait_terminal(quick->id).state, JobState::kSucceeded);
    auto failing = (*queue)->Submit("test", "", "fail");
    const JobRecord failed = wait_terminal(failing->id);
    EXPECT_EQ(failed.state, JobState::kFailed);
    EXPECT_EQ(failed.error_code, static_cast<int>(absl::StatusCode::kFailedPrecondition));
    EXPECT_EQ(failed.error_message, "robot e-stopped");
    EXPECT_EQ((*queue)->Cancel(quick->id).status().code(), absl::StatusCode::kFailedPrecondition);

    // One lane worker: the second long job waits, and a cancel takes it out at once.
    auto first = (*queue)->Submit("test", "r1", "long");
    auto second = (*queue)->Submit("test", "r2", "long");
    ASSERT_TRUE(first.ok() && second.ok());
    EXPECT_EQ((*queue)->Submit("test", "r1", "other").status().code(),
              absl::StatusCode::kAlreadyExists);
    EXPECT_EQ((*queue)->Submit("test", "r1", "long")->id, first->id);
    while (!started) std::this_thread::sleep_for(std::chrono::milliseconds(5));
    auto cancelled = (*queue)->Cancel(second->id);
    ASSERT_TRUE(cancelled.ok());
    EXPECT_EQ(cancelled->state, JobState::kCancelled);
    // Cancel the running one, then leave a third running for the shutdown.
    ASSERT_TRUE((*queue)->Cancel(first->id).ok());
    EXPECT_EQ(wait_terminal(first->id).state, JobState::kCancelled);
    EXPECT_EQ((*queue)->Cancel(first->id)->state, JobState::kCancelled);  // idempotent
    started = false;
    auto third = (*queue)->Submit("test", "", "long");
    running_id = third->id;
    while (!started) std::this_thread::sleep_for(std::chrono::milliseconds(5));
    (*queue)->Shutdown();
    EXPECT_EQ((*queue)->Get(running_id)->state, JobState::kInterrupted);
  }
  // A job left RUNNING by a process that died is INTERRUPTED on the next start.
  auto crashed = (*store)->Get(running_id);
  crashed->state = JobState::kRunning;
  crashed->end_time_ns = 0;
  ASSERT_TRUE((*store)->Update(*crashed).ok());
  auto queue = JobQueue::Create(store->get(), {{"robot", 1}});
  JobTypeOptions options;
  options.lane = "robot";
  ASSERT_TRUE(
      (*queue)->RegisterType("test", options, [](JobContext&) { return absl::OkStatus(); }).ok());
  ASSERT_TRUE((*queue)->Start().ok());
  const JobRecord recovered = *(*queue)->Get(running_id);
  EXPECT_EQ(recovered.state, JobState::kInterrupted);
  EXPECT_NE(recovered.error_message.find("not resumed"), std::string::npos);
}

}  // namespace
}  // namespace don::server
