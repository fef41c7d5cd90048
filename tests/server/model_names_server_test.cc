// Model names, versions and labels over loopback gRPC (models.proto): a real DonServer in this
// process training tiny models (ResNet-18, 64x48, 4 steps) into one model name.

#include <unistd.h>

#include <atomic>
#include <chrono>
#include <filesystem>
#include <functional>
#include <mutex>
#include <optional>
#include <set>
#include <thread>

#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "proto/don/v1/descriptors.grpc.pb.h"
#include "proto/don/v1/grasping.grpc.pb.h"
#include "proto/don/v1/models.grpc.pb.h"
#include "proto/don/v1/training.grpc.pb.h"
#include "server/log.h"
#include "server/server.h"
#include "tests/server/training_fixture.h"

namespace don::server {
namespace {
namespace fs = std::filesystem;
using std::chrono::milliseconds;

class ModelNamesServerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    SetLoggingEnabled(false);
    data_dir_ = fs::temp_directory_path() /
                ("don_model_names_server_test_" + std::to_string(getpid()) + "_" +
                 ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(data_dir_);
    scenes_ = testing::ImportProcessedScenes(data_dir_, 2);
    ASSERT_EQ(scenes_.size(), 2u);
    StartServer();
  }
  void TearDown() override {
    if (server_) server_->Shutdown(milliseconds(100));
    server_.reset();
    fs::remove_all(data_dir_);
  }

  void StartServer() {
    ServerOptions options;
    options.address = "127.0.0.1:0";
    options.data_dir = data_dir_;
    options.camera_scale = 0.25;
    auto server = DonServer::Start(options);
    ASSERT_TRUE(server.ok()) << server.status();
    server_ = std::move(*server);
    grpc::ChannelArguments arguments;
    arguments.SetMaxReceiveMessageSize(64 << 20);
    auto channel = grpc::CreateCustomChannel("127.0.0.1:" + std::to_string(server_->port()),
                                             grpc::InsecureChannelCredentials(), arguments);
    training_ = v1::TrainingService::NewStub(channel);
    models_ = v1::ModelService::NewStub(channel);
    descriptors_ = v1::DescriptorService::NewStub(channel);
    grasping_ = v1::GraspingService::NewStub(channel);
  }

  static grpc::Status Simple(const std::function<grpc::Status(grpc::ClientContext*)>& call) {
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(60));
    return call(&context);
  }

  // Trains a 4-step model named `model_name`; returns its finished job.
  v1::Job TrainInto(const std::string& model_name) {
    v1::SubmitTrainingRequest request = testing::TinyTraining(scenes_, 4);
    request.set_model_name(model_name);
    v1::Job job;
    const grpc::Status submitted =
        Simple([&](auto* c) { return training_->SubmitTraining(c, request, &job); });
    EXPECT_TRUE(submitted.ok()) << submitted.error_message();
    v1::GetTrainingRequest get;
    get.set_name(job.name());
    for (int i = 0; i < 12000 && job.state() < v1::JOB_STATE_SUCCEEDED; ++i) {
      std::this_thread::sleep_for(milliseconds(10));
      EXPECT_TRUE(Simple([&](auto* c) { return training_->GetTraining(c, get, &job); }).ok());
    }
    EXPECT_EQ(job.state(), v1::JOB_STATE_SUCCEEDED) << job.DebugString();
    return job;
  }

  grpc::Status GetModel(const std::string& name, v1::Model* model) {
    v1::GetModelRequest request;
    request.set_name(name);
    return Simple([&](auto* c) { return models_->GetModel(c, request, model); });
  }
  grpc::Status SetLabel(const std::string& model_name, const std::string& label, int64_t version,
                        v1::Model* model) {
    v1::SetModelLabelRequest request;
    request.set_model_name(model_name);
    request.set_label(label);
    request.set_version(version);
    return Simple([&](auto* c) { return models_->SetModelLabel(c, request, model); });
  }
  grpc::Status Compute(const std::string& model, v1::ComputeDescriptorsResponse* response) {
    v1::ComputeDescriptorsRequest request;
    request.set_model(model);
    v1::Image* image = request.mutable_image()->mutable_image();
    image->set_width(64);
    image->set_height(48);
    image->set_encoding(v1::Image::ENCODING_RGB8);
    image->set_data(std::string(64 * 48 * 3, static_cast<char>(100)));
    return Simple([&](auto* c) { return descriptors_->ComputeDescriptors(c, request, response); });
  }

  static void ExpectError(const grpc::Status& status, grpc::StatusCode code,
                          const std::vector<std::string>& mentions) {
    EXPECT_EQ(status.error_code(), code) << status.error_message();
    for (const std::string& text : mentions) {
      EXPECT_NE(status.error_message().find(text), std::string::npos)
          << "\"" << status.error_message() << "\" does not mention \"" << text << "\"";
    }
  }

  fs::path data_dir_;
  std::vector<std::string> scenes_;
  std::unique_ptr<DonServer> server_;
  std::unique_ptr<v1::TrainingService::Stub> training_;
  std::unique_ptr<v1::ModelService::Stub> models_;
  std::unique_ptr<v1::DescriptorService::Stub> descriptors_;
  std::unique_ptr<v1::GraspingService::Stub> grasping_;
};

TEST_F(ModelNamesServerTest, TwoTrainingsBecomeVersionsAndEveryFormResolvesAcrossARestart) {
  const v1::Job first = TrainInto("mug");
  const v1::Job second = TrainInto("mug");
  ASSERT_EQ(first.training().model_name(), "mug");
  ASSERT_EQ(first.training().model_version(), 1);
  ASSERT_EQ(second.training().model_version(), 2);
  const std::string v1_id = first.training().model();  // "models/{id}"
  const std::string v2_id = second.training().model();

  v1::Model model;
  ASSERT_TRUE(GetModel(v1_id, &model).ok());
  EXPECT_EQ(model.model_name(), "mug");
  EXPECT_EQ(model.version(), 1);
  EXPECT_TRUE(model.ready());
  ASSERT_TRUE(GetModel("models/mug", &model).ok());  // the newest version
  EXPECT_EQ(model.name(), v2_id);
  ASSERT_TRUE(GetModel("models/mug/versions/1", &model).ok());
  EXPECT_EQ(model.name(), v1_id);
  ExpectError(GetModel("models/mug@stable", &model), grpc::StatusCode::NOT_FOUND,
              {"name", "models/mug@stable", "label stable"});

  ASSERT_TRUE(SetLabel("mug", "stable", 1, &model).ok());
  EXPECT_EQ(model.name(), v1_id);
  EXPECT_EQ(std::vector<std::string>(model.labels().begin(), model.labels().end()),
            std::vector<std::string>{"stable"});
  ASSERT_TRUE(SetLabel("mug", "canary", 2, &model).ok());
  ASSERT_TRUE(GetModel("models/mug@stable", &model).ok());
  EXPECT_EQ(model.name(), v1_id);

  // Every call that takes a model takes the forms; a reference keeps the resolved id.
  v1::ComputeDescriptorsResponse described;
  ASSERT_TRUE(Compute("models/mug@canary", &described).ok());
  EXPECT_EQ(described.model(), v2_id);
  v1::SetReferenceRequest set_reference;
  set_reference.set_model("models/mug@stable");
  set_reference.mutable_image()->set_frame(
      scenes_[0] + "/frames/" +
      std::to_string(scene::SceneLog::Open(data_dir_ / scenes_[0])->FrameIndices().front()));
  set_reference.set_u(30);
  set_reference.set_v(20);
  set_reference.set_max_views(1);
  v1::Reference reference;
  const grpc::Status referenced =
      Simple([&](auto* c) { return grasping_->SetReference(c, set_reference, &reference); });
  ASSERT_TRUE(referenced.ok()) << referenced.error_message();
  EXPECT_EQ(reference.model(), v1_id);

  // Unknown names, labels and versions: NOT_FOUND naming the field and the value.
  ExpectError(GetModel("models/mug/versions/3", &model), grpc::StatusCode::NOT_FOUND,
              {"name", "models/mug/versions/3", "no version 3"});
  ExpectError(GetModel("models/cup", &model), grpc::StatusCode::NOT_FOUND, {"name", "cup"});
  ExpectError(GetModel("models/cup@stable", &model), grpc::StatusCode::NOT_FOUND,
              {"name", "models/cup@stable"});
  ExpectError(Compute("models/mug@old", &described), grpc::StatusCode::NOT_FOUND,
              {"model", "models/mug@old"});
  // Malformed: INVALID_ARGUMENT.
  for (const std::string bad :
       {"mug", "models/Mug", "models/mug/versions/0", "models/mug/versions/01", "models/mug@"}) {
    ExpectError(GetModel(bad, &model), grpc::StatusCode::INVALID_ARGUMENT, {"name", bad});
  }
  ExpectError(Compute("models/mug@", &described), grpc::StatusCode::INVALID_ARGUMENT,
              {"model", "models/mug@"});
  ExpectError(SetLabel("mug", "stable", 3, &model), grpc::StatusCode::NOT_FOUND,
              {"version", "no version 3"});
  ExpectError(SetLabel("cup", "stable", 1, &model), grpc::StatusCode::NOT_FOUND,
              {"model_name", "cup"});
  ExpectError(SetLabel("mug", "Stable!", 1, &model), grpc::StatusCode::INVALID_ARGUMENT,
              {"label", "Stable!"});
  ExpectError(SetLabel("mug", "stable", 0, &model), grpc::StatusCode::INVALID_ARGUMENT,
              {"version", "0"});
  v1::SubmitTrainingRequest bad_name = testing::TinyTraining(scenes_, 4);
  v1::Job job;
  for (const std::string& bad :
       std::vector<std::string>{"Mug", "0123456789abcdef", std::string(64, 'm')}) {
    bad_name.set_model_name(bad);
    ExpectError(Simple([&](auto* c) { return training_->SubmitTraining(c, bad_name, &job); }),
                grpc::StatusCode::INVALID_ARGUMENT, {"model_name", bad});
  }
  // A labelled version cannot be deleted.
  v1::DeleteModelRequest remove;
  remove.set_name("models/mug@stable");
  v1::DeleteModelResponse removed;
  ExpectError(Simple([&](auto* c) { return models_->DeleteModel(c, remove, &removed); }),
              grpc::StatusCode::FAILED_PRECONDITION, {"name", "stable"});

  // Labels live in the server's database.
  server_->Shutdown(milliseconds(200));
  server_.reset();
  StartServer();
  ASSERT_TRUE(GetModel("models/mug@stable", &model).ok());
  EXPECT_EQ(model.name(), v1_id);
  ASSERT_TRUE(GetModel("models/mug@canary", &model).ok());
  EXPECT_EQ(model.name(), v2_id);
  v1::ListModelsRequest list;
  list.set_model_name("mug");
  v1::ListModelsResponse listed;
  ASSERT_TRUE(Simple([&](auto* c) { return models_->ListModels(c, list, &listed); }).ok());
  ASSERT_EQ(listed.models_size(), 2);
  EXPECT_EQ(listed.models(0).version(), 2);  // newest first
  EXPECT_EQ(listed.models(0).labels(0), "canary");
  EXPECT_EQ(listed.models(1).version(), 1);
  EXPECT_EQ(listed.models(1).labels(0), "stable");
  EXPECT_TRUE(listed.models(0).ready());

  v1::DeleteModelLabelRequest unlabel;
  unlabel.set_model_name("mug");
  unlabel.set_label("canary");
  v1::DeleteModelLabelResponse unlabelled;
  ASSERT_TRUE(
      Simple([&](auto* c) { return models_->DeleteModelLabel(c, unlabel, &unlabelled); }).ok());
  ExpectError(Simple([&](auto* c) { return models_->DeleteModelLabel(c, unlabel, &unlabelled); }),
              grpc::StatusCode::NOT_FOUND, {"label", "canary"});
  ExpectError(GetModel("models/mug@canary", &model), grpc::StatusCode::NOT_FOUND, {"canary"});
}

// A label moved with expected_version is a compare-and-set: a stale move is ABORTED, names the
// version the label points at now, and changes nothing.
TEST_F(ModelNamesServerTest, ExpectedVersionMakesALabelMoveACompareAndSet) {
  const std::string v1_id = TrainInto("mug").training().model();
  const std::string v2_id = TrainInto("mug").training().model();
  auto set = [&](int64_t version, std::optional<int64_t> expected, v1::Model* model) {
    v1::SetModelLabelRequest request;
    request.set_model_name("mug");
    request.set_label("stable");
    request.set_version(version);
    if (expected) request.set_expected_version(*expected);
    return Simple([&](auto* c) { return models_->SetModelLabel(c, request, model); });
  };
  v1::Model model;
  ASSERT_TRUE(set(1, 0, &model).ok());  // 0: create only
  EXPECT_EQ(model.name(), v1_id);
  ExpectError(set(2, 0, &model), grpc::StatusCode::ABORTED,
              {"expected_version", "points at version 1"});
  ExpectError(set(2, 2, &model), grpc::StatusCode::ABORTED,
              {"expected_version", "points at version 1", "not version 2"});
  ASSERT_TRUE(GetModel("models/mug@stable", &model).ok());
  EXPECT_EQ(model.name(), v1_id);  // unchanged
  ASSERT_TRUE(set(2, 1, &model).ok());
  EXPECT_EQ(model.name(), v2_id);
  ExpectError(set(1, 1, &model), grpc::StatusCode::ABORTED, {"points at version 2"});
  ExpectError(set(1, -1, &model), grpc::StatusCode::INVALID_ARGUMENT, {"expected_version", "-1"});
  ASSERT_TRUE(set(1, std::nullopt, &model).ok());  // unset: unconditional
  EXPECT_EQ(model.name(), v1_id);
}

// A name whose first version is still training is not ready (FAILED_PRECONDITION naming the
// job), not unknown; a name nobody trains stays NOT_FOUND.
TEST_F(ModelNamesServerTest, ANameStillTrainingIsNotReadyRatherThanUnknown) {
  v1::SubmitTrainingRequest request = testing::TinyTraining(scenes_, 100000, 1000);
  request.set_model_name("bowl");
  v1::Job job;
  ASSERT_TRUE(Simple([&](auto* c) { return training_->SubmitTraining(c, request, &job); }).ok());
  v1::Model model;
  const std::string job_id = job.name().substr(job.name().find('/') + 1);
  ExpectError(GetModel("models/bowl", &model), grpc::StatusCode::FAILED_PRECONDITION,
              {"name", "models/bowl", "not ready", job_id});
  v1::ComputeDescriptorsResponse described;
  ExpectError(Compute("models/bowl", &described), grpc::StatusCode::FAILED_PRECONDITION,
              {"model", "not ready", job_id});
  ExpectError(GetModel("models/cup", &model), grpc::StatusCode::NOT_FOUND, {"cup"});
  v1::CancelTrainingRequest cancel;
  cancel.set_name(job.name());
  ASSERT_TRUE(Simple([&](auto* c) { return training_->CancelTraining(c, cancel, &job); }).ok());
  v1::GetTrainingRequest get;
  get.set_name(job.name());
  for (int i = 0; i < 3000 && job.state() < v1::JOB_STATE_SUCCEEDED; ++i) {
    std::this_thread::sleep_for(milliseconds(10));
    ASSERT_TRUE(Simple([&](auto* c) { return training_->GetTraining(c, get, &job); }).ok());
  }
  ExpectError(GetModel("models/bowl", &model), grpc::StatusCode::NOT_FOUND, {"bowl"});
}

// Issue 30, done-when 4: `stable` moves from version 1 to 2 while a client keeps describing
// with models/mug@stable; no call fails and both versions answer.
TEST_F(ModelNamesServerTest, MovingStableUnderLoadFailsNoCall) {
  const std::string v1_id = TrainInto("mug").training().model();
  const std::string v2_id = TrainInto("mug").training().model();
  v1::Model model;
  ASSERT_TRUE(SetLabel("mug", "stable", 1, &model).ok());

  std::atomic<bool> stop{false};
  std::atomic<int> calls{0}, failures{0};
  std::mutex mutex;
  std::set<std::string> answered;
  std::string first_failure;
  auto client = [&] {
    while (!stop.load()) {
      v1::ComputeDescriptorsResponse response;
      const grpc::Status status = Compute("models/mug@stable", &response);
      std::lock_guard<std::mutex> lock(mutex);
      ++calls;
      if (!status.ok()) {
        if (failures++ == 0) first_failure = status.error_message();
      } else {
        answered.insert(response.model());
      }
    }
  };
  std::vector<std::thread> clients;
  for (int i = 0; i < 2; ++i) clients.emplace_back(client);
  auto wait_for = [&](const std::function<bool()>& done) {
    for (int i = 0; i < 6000 && !done(); ++i) std::this_thread::sleep_for(milliseconds(10));
  };
  wait_for([&] { return calls.load() >= 5; });
  ASSERT_TRUE(SetLabel("mug", "stable", 2, &model).ok());
  EXPECT_EQ(model.name(), v2_id);
  const int moved_at = calls.load();
  wait_for([&] {
    std::lock_guard<std::mutex> lock(mutex);
    return answered.count(v2_id) > 0 && calls.load() >= moved_at + 5;
  });
  stop = true;
  for (std::thread& thread : clients) thread.join();
  EXPECT_EQ(failures.load(), 0) << first_failure;
  EXPECT_GE(calls.load(), 10);
  EXPECT_EQ(answered, (std::set<std::string>{v1_id, v2_id}));
}

}  // namespace
}  // namespace don::server
