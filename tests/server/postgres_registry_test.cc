// The registry (scenes, models, names, labels) in a shared PostgreSQL database, against a real
// PostgreSQL server (tests/server/postgres_process.h; skipped when its binaries are missing):
// two connections and stores on one database and one data root stand for two servers.

#include <algorithm>
#include <atomic>
#include <filesystem>
#include <fstream>
#include <memory>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "gtest/gtest.h"
#include "server/log.h"
#include "server/model_store.h"
#include "server/postgres_db.h"
#include "server/scene_store.h"
#include "tests/server/postgres_fixture.h"

namespace don::server {
namespace {
namespace fs = std::filesystem;

TEST(PostgresPlaceholdersTest, RewritesPlaceholdersOutsideQuotedText) {
  EXPECT_EQ(PostgresPlaceholders("SELECT a FROM t WHERE b = ?1 AND c < ?12"),
            "SELECT a FROM t WHERE b = $1 AND c < $12");
  EXPECT_EQ(PostgresPlaceholders("SELECT '?1', \"?2\" WHERE x = ?3"),
            "SELECT '?1', \"?2\" WHERE x = $3");
  EXPECT_EQ(PostgresPlaceholders("SELECT ? , ?x"), "SELECT ? , ?x");
}

class PostgresRegistryTest : public testing::PostgresTest {
 protected:
  void SetUp() override {
    SetUpDatabase("r_");
    if (IsSkipped() || HasFatalFailure()) return;
    dir_ = fs::temp_directory_path() /
           ("don_pg_registry_" + std::to_string(getpid()) + "_" + database_);
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override {
    if (!dir_.empty()) fs::remove_all(dir_);
  }

  // One server: its own connection, the shared data root.
  struct Server {
    std::unique_ptr<PostgresDb> db;
    std::unique_ptr<SceneStore> scenes;
    std::unique_ptr<ModelStore> models;
  };
  Server NewServer() {
    Server server;
    auto db = PostgresDb::Open(Uri());
    EXPECT_TRUE(db.ok()) << db.status();
    if (!db.ok()) return server;
    server.db = std::move(*db);
    auto scenes = SceneStore::Create(server.db.get(), dir_ / "scenes", false);
    EXPECT_TRUE(scenes.ok()) << scenes.status();
    auto models = ModelStore::Create(server.db.get(), dir_ / "models");
    EXPECT_TRUE(models.ok()) << models.status();
    if (scenes.ok()) server.scenes = std::move(*scenes);
    if (models.ok()) server.models = std::move(*models);
    return server;
  }

  static absl::Status CommitModel(ModelStore& store, const std::string& id,
                                  const std::string& model_name) {
    auto training = store.TrainingDir(id);
    if (!training.ok()) return training.status();
    std::ofstream(*training / "model.pt") << "weights";
    ModelRecord record;
    record.id = id;
    record.job_id = "job-" + id;
    record.scenes = {"s1", "s2"};
    record.preset = "cpu-default";
    record.steps = 9000;
    record.final_loss = 1.2196;
    record.backbone = "resnet18";
    record.descriptor_dim = 16;
    record.normalize_descriptors = true;
    record.image_width = 320;
    record.image_height = 240;
    record.create_time_ns = 1766570000123456789;  // past 2^32 and 2^53: a BIGINT
    record.model_name = model_name;
    return store.Commit(record);
  }

  fs::path dir_;
};

TEST_F(PostgresRegistryTest, AScenesRecordIsSeenByTheOtherServerAndDeletedForBoth) {
  Server a = NewServer(), b = NewServer();
  ASSERT_TRUE(a.scenes && b.scenes);
  auto staging = a.scenes->MakeStagingDir("0123456789abcdef");
  ASSERT_TRUE(staging.ok()) << staging.status();
  std::ofstream(*staging / "frame.txt") << "rgb";
  SceneRecord record;
  record.id = "0123456789abcdef";
  record.job_id = "job-1";
  record.request_id = "import-7";
  record.objects = {"mug", "cap"};
  record.frame_count = 260;
  record.create_time_ns = 1766570000123456789;
  ASSERT_TRUE(a.scenes->Commit(record).ok());

  auto seen = b.scenes->Get("0123456789abcdef");
  ASSERT_TRUE(seen.ok()) << seen.status();
  EXPECT_EQ(seen->job_id, "job-1");
  EXPECT_EQ(seen->objects, (std::vector<std::string>{"mug", "cap"}));
  EXPECT_EQ(seen->frame_count, 260);
  EXPECT_EQ(seen->create_time_ns, 1766570000123456789);
  EXPECT_GT(seen->sequence, 0);
  auto by_request = b.scenes->FindByRequestId("import-7");
  ASSERT_TRUE(by_request.ok()) << by_request.status();
  EXPECT_EQ(by_request->id, record.id);
  auto listed = b.scenes->List(0, 10);
  ASSERT_TRUE(listed.ok()) << listed.status();
  ASSERT_EQ(listed->size(), 1u);
  auto dir = b.scenes->SceneDir(record.id);
  ASSERT_TRUE(dir.ok());
  EXPECT_TRUE(fs::exists(*dir / "frame.txt"));
  // Paging: nothing before the first sequence.
  auto before = b.scenes->List(seen->sequence, 10);
  ASSERT_TRUE(before.ok()) << before.status();
  EXPECT_TRUE(before->empty());

  ASSERT_TRUE(b.scenes->Delete(record.id).ok());
  EXPECT_EQ(a.scenes->Get(record.id).status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(a.scenes->Delete(record.id).code(), absl::StatusCode::kNotFound);
  EXPECT_FALSE(fs::exists(*dir));
}

TEST_F(PostgresRegistryTest, ModelsKeepTheirFieldsAndVersionsAcrossServers) {
  Server a = NewServer(), b = NewServer();
  ASSERT_TRUE(a.models && b.models);
  const absl::Status committed = CommitModel(*a.models, "00000000000000a1", "mug");
  ASSERT_TRUE(committed.ok()) << committed;
  auto model = b.models->Get("00000000000000a1");
  ASSERT_TRUE(model.ok()) << model.status();
  EXPECT_EQ(model->scenes, (std::vector<std::string>{"s1", "s2"}));
  EXPECT_EQ(model->steps, 9000);
  EXPECT_DOUBLE_EQ(model->final_loss, 1.2196);
  EXPECT_EQ(model->descriptor_dim, 16);
  EXPECT_TRUE(model->normalize_descriptors);
  EXPECT_EQ(model->image_width, 320);
  EXPECT_EQ(model->create_time_ns, 1766570000123456789);
  EXPECT_EQ(model->model_name, "mug");
  EXPECT_EQ(model->version, 1);
  // The next version of the name, committed by the other server.
  ASSERT_TRUE(CommitModel(*b.models, "00000000000000b2", "mug").ok());
  auto second = a.models->GetVersion("mug", 2);
  ASSERT_TRUE(second.ok()) << second.status();
  EXPECT_EQ(second->id, "00000000000000b2");
  auto named = a.models->HasModelName("mug");
  ASSERT_TRUE(named.ok());
  EXPECT_TRUE(*named);

  // A label set by one server moves for both; a compare-and-set against a stale version fails.
  ASSERT_TRUE(a.models->SetLabel("mug", "stable", 1).ok());
  auto stable = b.models->GetLabelled("mug", "stable");
  ASSERT_TRUE(stable.ok()) << stable.status();
  EXPECT_EQ(stable->id, "00000000000000a1");
  ASSERT_TRUE(b.models->SetLabel("mug", "stable", 2, 1).ok());
  EXPECT_EQ(a.models->SetLabel("mug", "stable", 1, 1).code(), absl::StatusCode::kAborted);
  auto moved = a.models->LabelVersion("mug", "stable");
  ASSERT_TRUE(moved.ok()) << moved.status();
  EXPECT_EQ(*moved, 2);
  // A labelled version cannot be deleted, from either server.
  EXPECT_EQ(a.models->Delete("00000000000000b2").code(), absl::StatusCode::kFailedPrecondition);
  ASSERT_TRUE(b.models->RemoveLabel("mug", "stable").ok());
  EXPECT_TRUE(a.models->Delete("00000000000000b2").ok());
  EXPECT_EQ(b.models->Get("00000000000000b2").status().code(), absl::StatusCode::kNotFound);
}

TEST_F(PostgresRegistryTest, ConcurrentCommitsFromTwoServersGetDistinctVersions) {
  Server a = NewServer(), b = NewServer();
  ASSERT_TRUE(a.models && b.models);
  constexpr int kEach = 10;
  std::atomic<int> failures{0};
  auto commit = [&](ModelStore* store, char server) {
    for (int i = 0; i < kEach; ++i) {
      const std::string id = std::string("00000000000000") + server + static_cast<char>('0' + i);
      if (!CommitModel(*store, id, "cap").ok()) ++failures;
    }
  };
  std::thread ta(commit, a.models.get(), 'a'), tb(commit, b.models.get(), 'b');
  ta.join();
  tb.join();
  EXPECT_EQ(failures.load(), 0);
  auto versions = a.models->ListVersions("cap");
  ASSERT_TRUE(versions.ok()) << versions.status();
  std::set<int64_t> numbers;
  for (const ModelRecord& model : *versions) numbers.insert(model.version);
  EXPECT_EQ(numbers.size(), 2u * kEach);
  EXPECT_EQ(*numbers.begin(), 1);
  EXPECT_EQ(*numbers.rbegin(), 2 * kEach);
}

}  // namespace
}  // namespace don::server
