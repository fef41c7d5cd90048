#include "server/model_names.h"

#include <unistd.h>

#include <filesystem>
#include <fstream>

#include "gtest/gtest.h"
#include "server/model_store.h"
#include "server/sqlite_db.h"

namespace don::server {
namespace {
namespace fs = std::filesystem;
using Kind = ModelReference::Kind;

TEST(ParseModelReferenceTest, ParsesTheFourForms) {
  auto id = ParseModelReference("models/0123456789abcdef", "model");
  ASSERT_TRUE(id.ok()) << id.status();
  EXPECT_EQ(id->kind, Kind::kIdOrName);
  EXPECT_EQ(id->id_or_name, "0123456789abcdef");
  auto name = ParseModelReference("models/mug", "model");
  ASSERT_TRUE(name.ok()) << name.status();
  EXPECT_EQ(name->kind, Kind::kIdOrName);
  EXPECT_EQ(name->id_or_name, "mug");
  auto label = ParseModelReference("models/mug-2@stable", "model");
  ASSERT_TRUE(label.ok()) << label.status();
  EXPECT_EQ(label->kind, Kind::kLabel);
  EXPECT_EQ(label->model_name, "mug-2");
  EXPECT_EQ(label->label, "stable");
  auto version = ParseModelReference("models/mug_b/versions/12", "model");
  ASSERT_TRUE(version.ok()) << version.status();
  EXPECT_EQ(version->kind, Kind::kVersion);
  EXPECT_EQ(version->model_name, "mug_b");
  EXPECT_EQ(version->version, 12);
}

TEST(ParseModelReferenceTest, RejectsMalformedNamesNamingTheFieldAndValue) {
  for (const char* bad :
       {"", "mug", "jobs/mug", "models/", "models/Mug", "models/-mug", "models/mug@",
        "models/@stable", "models/mug@Stable", "models/mug@a@b", "models/mug/versions/",
        "models/mug/versions/0", "models/mug/versions/01", "models/mug/versions/+1",
        "models/mug/versions/1x", "models/mug/versions/9999999999", "models/mug/version/1",
        "models/../x", "models/mug/versions/1@stable"}) {
    const absl::Status status = ParseModelReference(bad, "reference.model").status();
    EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument) << bad;
    EXPECT_NE(status.message().find("reference.model"), std::string::npos) << status;
    if (*bad != '\0') EXPECT_NE(status.message().find(bad), std::string::npos) << status;
  }
}

TEST(ValidateModelNameTest, AcceptsNamesAndRefusesIdLookalikes) {
  EXPECT_TRUE(ValidateModelName("mug", "model_name").ok());
  EXPECT_TRUE(ValidateModelName("a", "model_name").ok());
  EXPECT_TRUE(ValidateModelName(std::string(63, 'a'), "model_name").ok());
  EXPECT_TRUE(ValidateModelName("0123456789abcdeg", "model_name").ok());  // not hex
  for (const std::string& bad : {std::string(), std::string(64, 'a'), std::string("Mug"),
                                 std::string("_mug"), std::string("mug cup"), std::string("mug/1"),
                                 std::string("mug@x"), std::string("0123456789abcdef")}) {
    const absl::Status status = ValidateModelName(bad, "model_name");
    EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument) << bad;
    EXPECT_NE(status.message().find("model_name"), std::string::npos) << status;
  }
  EXPECT_TRUE(ValidateModelLabel("0123456789abcdef", "label").ok());
  EXPECT_EQ(ValidateModelLabel("Stable", "label").code(), absl::StatusCode::kInvalidArgument);
}

// The store: versions per name, never reused; labels move in place and survive reopening.
class ModelStoreNamesTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("don_model_store_names_" + std::to_string(getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    Open();
  }
  void TearDown() override {
    store_.reset();
    db_.reset();
    fs::remove_all(dir_);
  }
  void Open() {
    store_.reset();
    db_.reset();
    auto db = SqliteDb::Open(dir_ / "don.db");
    ASSERT_TRUE(db.ok()) << db.status();
    db_ = std::move(*db);
    auto store = ModelStore::Create(db_.get(), dir_ / "models");
    ASSERT_TRUE(store.ok()) << store.status();
    store_ = std::move(*store);
  }
  // Commits a model folder with an empty model.pt as `id`, named `model_name`.
  int64_t CommitModel(const std::string& id, const std::string& model_name) {
    auto training = store_->TrainingDir(id);
    EXPECT_TRUE(training.ok());
    std::ofstream(*training / "model.pt") << "weights";
    ModelRecord record;
    record.id = id;
    record.job_id = id;
    record.backbone = "resnet18";
    record.model_name = model_name;
    record.version = 99;  // ignored: the store assigns it
    EXPECT_TRUE(store_->Commit(record).ok());
    auto committed = store_->Get(id);
    EXPECT_TRUE(committed.ok());
    return committed.ok() ? committed->version : -1;
  }

  fs::path dir_;
  std::unique_ptr<SqliteDb> db_;
  std::unique_ptr<ModelStore> store_;
};

TEST_F(ModelStoreNamesTest, VersionsCountPerNameAndAreNeverReused) {
  EXPECT_EQ(CommitModel("a1", "mug"), 1);
  EXPECT_EQ(CommitModel("a2", "mug"), 2);
  EXPECT_EQ(CommitModel("b1", "hat"), 1);
  EXPECT_EQ(CommitModel("u1", ""), 0);
  EXPECT_TRUE(store_->Commit(*store_->Get("a2")).ok());  // idempotent: no new version
  EXPECT_EQ(store_->Get("a2")->version, 2);
  ASSERT_TRUE(store_->Delete("a2").ok());
  EXPECT_EQ(CommitModel("a3", "mug"), 3);
  auto versions = store_->ListVersions("mug");
  ASSERT_TRUE(versions.ok());
  ASSERT_EQ(versions->size(), 2u);
  EXPECT_EQ((*versions)[0].id, "a3");
  EXPECT_EQ((*versions)[1].id, "a1");
  EXPECT_EQ(store_->GetVersion("mug", 2).status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(store_->GetVersion("mug", 3)->id, "a3");
  EXPECT_TRUE(*store_->HasModelName("mug"));
  EXPECT_FALSE(*store_->HasModelName("cup"));
}

TEST_F(ModelStoreNamesTest, LabelsMoveSurviveReopeningAndProtectTheirVersion) {
  CommitModel("a1", "mug");
  CommitModel("a2", "mug");
  ASSERT_TRUE(store_->SetLabel("mug", "stable", 1).ok());
  ASSERT_TRUE(store_->SetLabel("mug", "canary", 2).ok());
  EXPECT_EQ(store_->SetLabel("mug", "stable", 5).code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(*store_->LabelVersion("mug", "stable"), 1);  // unchanged by the failed move
  EXPECT_EQ(store_->Get("a1")->labels, std::vector<std::string>{"stable"});
  const absl::Status refused = store_->Delete("a1");
  EXPECT_EQ(refused.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_NE(refused.message().find("stable"), std::string::npos) << refused;
  ASSERT_TRUE(store_->SetLabel("mug", "stable", 2).ok());
  Open();  // as after a restart
  EXPECT_EQ(*store_->LabelVersion("mug", "stable"), 2);
  EXPECT_EQ(store_->GetLabelled("mug", "stable")->id, "a2");
  EXPECT_EQ(store_->GetLabelled("mug", "beta").status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(store_->Get("a2")->labels, (std::vector<std::string>{"canary", "stable"}));
  EXPECT_TRUE(store_->Get("a1")->labels.empty());
  EXPECT_TRUE(store_->Delete("a1").ok());
  ASSERT_TRUE(store_->RemoveLabel("mug", "canary").ok());
  EXPECT_EQ(store_->RemoveLabel("mug", "canary").code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(store_->LabelVersion("mug", "canary").status().code(), absl::StatusCode::kNotFound);
}

}  // namespace
}  // namespace don::server
