// Integration tests of TrainingService, ModelService and DescriptorService: a real DonServer in
// this process on a loopback port, called through the generated C++ clients, training tiny
// models (ResNet-18, 64x48) on imported processed scenes.

#include <unistd.h>

#include <chrono>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <sstream>
#include <thread>

#include "core/model/descriptor_model.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "proto/don/v1/descriptors.grpc.pb.h"
#include "proto/don/v1/jobs.grpc.pb.h"
#include "core/training/presets.h"
#include "proto/don/v1/models.grpc.pb.h"
#include "proto/don/v1/scenes.grpc.pb.h"
#include "proto/don/v1/training.grpc.pb.h"
#include "server/log.h"
#include "server/server.h"
#include "tests/server/training_fixture.h"

namespace don::server {
namespace {
namespace fs = std::filesystem;
using std::chrono::milliseconds;

class TrainingServerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    SetLoggingEnabled(false);
    data_dir_ = fs::temp_directory_path() /
                ("don_training_server_test_" + std::to_string(getpid()) + "_" +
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
    jobs_ = v1::JobService::NewStub(channel);
    scene_service_ = v1::SceneService::NewStub(channel);
  }

  grpc::Status Simple(const std::function<grpc::Status(grpc::ClientContext*)>& call) {
    grpc::ClientContext context;
    return call(&context);
  }

  v1::Job Submit(const v1::SubmitTrainingRequest& request) {
    v1::Job job;
    const grpc::Status status =
        Simple([&](auto* c) { return training_->SubmitTraining(c, request, &job); });
    EXPECT_TRUE(status.ok()) << status.error_message();
    return job;
  }

  // SubmitTraining fails with `code` and a message containing `text`.
  void ExpectSubmitError(const v1::SubmitTrainingRequest& request, grpc::StatusCode code,
                         const std::string& text) {
    v1::Job job;
    const grpc::Status s =
        Simple([&](auto* c) { return training_->SubmitTraining(c, request, &job); });
    EXPECT_EQ(s.error_code(), code) << s.error_message();
    EXPECT_NE(s.error_message().find(text), std::string::npos) << s.error_message();
  }

  v1::Job GetTraining(const std::string& name) {
    v1::GetTrainingRequest request;
    request.set_name(name);
    v1::Job job;
    EXPECT_TRUE(Simple([&](auto* c) { return training_->GetTraining(c, request, &job); }).ok());
    return job;
  }

  // Polls until `done(job)` or ~120 s pass (training shares the CPUs with other work).
  v1::Job WaitFor(const std::string& name, const std::function<bool(const v1::Job&)>& done) {
    v1::Job job;
    for (int i = 0; i < 12000; ++i) {
      job = GetTraining(name);
      if (done(job)) return job;
      std::this_thread::sleep_for(milliseconds(10));
    }
    ADD_FAILURE() << "timed out waiting on " << name << ": " << job.DebugString();
    return job;
  }
  static bool Terminal(const v1::Job& job) { return job.state() >= v1::JOB_STATE_SUCCEEDED; }
  static std::function<bool(const v1::Job&)> AtStep(int step) {
    return [step](const v1::Job& job) {
      return Terminal(job) || job.training().progress().step() >= step;
    };
  }

  v1::ImageSource Frame(int scene, int index) const {
    v1::ImageSource source;
    source.set_frame(scenes_[scene] + "/frames/" + std::to_string(index));
    return source;
  }
  int FirstFrameIndex(int scene) const {
    auto log = scene::SceneLog::Open(data_dir_ / scenes_[scene]);
    EXPECT_TRUE(log.ok());
    return log->FrameIndices().front();
  }
  static v1::ImageSource Uploaded(int width, int height, uint8_t value) {
    v1::ImageSource source;
    v1::Image* image = source.mutable_image();
    image->set_width(width);
    image->set_height(height);
    image->set_encoding(v1::Image::ENCODING_RGB8);
    image->set_data(std::string(static_cast<size_t>(width) * height * 3, static_cast<char>(value)));
    return source;
  }

  grpc::Status Compute(const std::string& model, const v1::ImageSource& image,
                       v1::ComputeDescriptorsResponse* response) {
    v1::ComputeDescriptorsRequest request;
    request.set_model(model);
    *request.mutable_image() = image;
    return Simple([&](auto* c) { return descriptors_->ComputeDescriptors(c, request, response); });
  }

  // Trains a 4-step model and returns its name.
  std::string TrainTinyModel() {
    const v1::Job job = Submit(testing::TinyTraining(scenes_, 4));
    const v1::Job done = WaitFor(job.name(), Terminal);
    EXPECT_EQ(done.state(), v1::JOB_STATE_SUCCEEDED) << done.DebugString();
    return done.training().model();
  }

  fs::path data_dir_;
  std::vector<std::string> scenes_;
  std::unique_ptr<DonServer> server_;
  std::unique_ptr<v1::TrainingService::Stub> training_;
  std::unique_ptr<v1::ModelService::Stub> models_;
  std::unique_ptr<v1::DescriptorService::Stub> descriptors_;
  std::unique_ptr<v1::JobService::Stub> jobs_;
  std::unique_ptr<v1::SceneService::Stub> scene_service_;
};

TEST_F(TrainingServerTest, TrainsWatchesAndRegistersTheModelWithItsLineage) {
  v1::SubmitTrainingRequest request = testing::TinyTraining(scenes_, 4);
  request.set_request_id("train-once");
  const v1::Job job = Submit(request);
  EXPECT_EQ(job.type(), v1::JOB_TYPE_TRAIN_MODEL);
  EXPECT_EQ(Submit(request).name(), job.name());  // idempotent by request_id

  grpc::ClientContext watch_context;
  v1::WatchTrainingRequest watch;
  watch.set_name(job.name());
  auto reader = training_->WatchTraining(&watch_context, watch);
  v1::Job update, last;
  std::vector<int> steps;
  while (reader->Read(&update)) {
    const v1::TrainingProgress& p = update.training().progress();
    if (p.step() > 0 && (steps.empty() || steps.back() != p.step())) {
      steps.push_back(p.step());
      EXPECT_EQ(p.total_steps(), 4);
      EXPECT_GT(p.loss(), 0.0);
      EXPECT_GE(p.hard_negative_rate(), 0.0);
      EXPECT_LE(p.hard_negative_rate(), 1.0);
      EXPECT_GT(p.steps_per_second(), 0.0);
      EXPECT_GE(p.eta_s(), 0.0);
      // The server's torch_threads (2), or fewer while other processes load the cores.
      EXPECT_GE(p.threads(), 1);
      EXPECT_LE(p.threads(), 2);
    }
    last = update;
  }
  ASSERT_TRUE(reader->Finish().ok());
  ASSERT_EQ(last.state(), v1::JOB_STATE_SUCCEEDED) << last.DebugString();
  ASSERT_FALSE(steps.empty());
  EXPECT_EQ(steps.back(), 4);
  EXPECT_TRUE(std::is_sorted(steps.begin(), steps.end()));
  EXPECT_EQ(last.training().resumed_from_step(), 0);
  EXPECT_EQ(last.training().steps(), 4);
  const std::string model_name = last.training().model();
  const std::string id = job.name().substr(std::string("jobs/").size());
  EXPECT_EQ(model_name, "models/" + id);

  v1::GetModelRequest get;
  get.set_name(model_name);
  v1::Model model;
  ASSERT_TRUE(Simple([&](auto* c) { return models_->GetModel(c, get, &model); }).ok());
  EXPECT_EQ(model.job(), job.name());
  ASSERT_EQ(model.scenes_size(), 2);
  EXPECT_EQ(model.scenes(0), scenes_[0]);
  EXPECT_EQ(model.preset(), "cpu-default");
  EXPECT_EQ(model.steps(), 4);
  EXPECT_EQ(model.backbone(), "resnet18");
  EXPECT_EQ(model.descriptor_dim(), 3);
  EXPECT_EQ(model.image_width(), 64);
  EXPECT_EQ(model.image_height(), 48);
  ASSERT_TRUE(model.has_metrics());
  EXPECT_GT(model.metrics().samples(), 0);
  EXPECT_GT(model.metrics().match_threshold(), 0.0);
  EXPECT_GT(model.size_bytes(), 1 << 20);
  for (const char* file :
       {"model.pt", "config.yaml", "training_log.csv", "descriptor_stats.yaml"}) {
    EXPECT_TRUE(fs::exists(data_dir_ / "models" / id / file)) << file;
  }
  EXPECT_FALSE(fs::exists(data_dir_ / "models" / (".training-" + id)));
  EXPECT_TRUE(model::DescriptorModel::Load((data_dir_ / "models" / id / "model.pt").string()).ok());

  v1::ListModelsResponse listed;
  ASSERT_TRUE(Simple([&](auto* c) { return models_->ListModels(c, {}, &listed); }).ok());
  ASSERT_EQ(listed.models_size(), 1);
  EXPECT_EQ(listed.models(0).name(), model_name);
  v1::ListTrainingsResponse trainings;
  ASSERT_TRUE(Simple([&](auto* c) { return training_->ListTrainings(c, {}, &trainings); }).ok());
  ASSERT_EQ(trainings.trainings_size(), 1);
  EXPECT_EQ(trainings.trainings(0).name(), job.name());
  v1::ListTrainingsRequest running_only;
  running_only.set_state(v1::JOB_STATE_RUNNING);
  ASSERT_TRUE(
      Simple([&](auto* c) { return training_->ListTrainings(c, running_only, &trainings); }).ok());
  EXPECT_EQ(trainings.trainings_size(), 0);

  v1::DeleteModelRequest remove;
  remove.set_name(model_name);
  v1::DeleteModelResponse removed;
  ASSERT_TRUE(Simple([&](auto* c) { return models_->DeleteModel(c, remove, &removed); }).ok());
  EXPECT_EQ(Simple([&](auto* c) { return models_->GetModel(c, get, &model); }).error_code(),
            grpc::StatusCode::NOT_FOUND);
  EXPECT_FALSE(fs::exists(data_dir_ / "models" / id));
  v1::ComputeDescriptorsResponse descriptors;
  EXPECT_EQ(Compute(model_name, Frame(0, FirstFrameIndex(0)), &descriptors).error_code(),
            grpc::StatusCode::NOT_FOUND);
}

TEST_F(TrainingServerTest, DescriptorsAndBestMatchesWithErrorsNamingTheField) {
  const std::string model = TrainTinyModel();
  ASSERT_FALSE(model.empty());
  const int index = FirstFrameIndex(0);

  // A stored frame: [48, 64, 3] float32.
  v1::ComputeDescriptorsResponse response;
  grpc::Status status = Compute(model, Frame(0, index), &response);
  ASSERT_TRUE(status.ok()) << status.error_message();
  const v1::Tensor tensor = response.descriptors();  // a copy: `response` is reused below
  ASSERT_EQ(tensor.shape_size(), 3);
  EXPECT_EQ(tensor.shape(0), 48);
  EXPECT_EQ(tensor.shape(1), 64);
  EXPECT_EQ(tensor.shape(2), 3);
  EXPECT_EQ(tensor.dtype(), v1::DTYPE_FLOAT32);
  ASSERT_EQ(tensor.data().size(), 48u * 64u * 3u * 4u);
  EXPECT_EQ(response.resolution(), v1::RESOLUTION_MODEL);
  EXPECT_DOUBLE_EQ(response.geometry().scale(), 1.0);
  // An uploaded image of another size: described at the model's 64x48 by default, at its own
  // size only when asked.
  ASSERT_TRUE(Compute(model, Uploaded(80, 60, 128), &response).ok());
  EXPECT_EQ(response.descriptors().shape(0), 48);
  EXPECT_EQ(response.descriptors().shape(1), 64);
  EXPECT_EQ(response.geometry().image_width(), 80);
  EXPECT_EQ(response.geometry().descriptor_width(), 64);
  EXPECT_DOUBLE_EQ(response.geometry().scale(), 0.8);
  v1::ComputeDescriptorsRequest full;
  full.set_model(model);
  *full.mutable_image() = Uploaded(80, 60, 128);
  full.set_resolution(v1::RESOLUTION_INPUT);
  ASSERT_TRUE(
      Simple([&](auto* c) { return descriptors_->ComputeDescriptors(c, full, &response); }).ok());
  EXPECT_EQ(response.descriptors().shape(0), 60);
  EXPECT_EQ(response.descriptors().shape(1), 80);
  EXPECT_EQ(response.resolution(), v1::RESOLUTION_INPUT);

  // Best match of a pixel of a frame, in that same frame and in another scene's frame: in the
  // same frame it is the pixel itself at distance 0.
  const int u = 30, v = 20;
  v1::FindBestMatchRequest match;
  match.set_model(model);
  *match.mutable_reference_pixel()->mutable_image() = Frame(0, index);
  match.mutable_reference_pixel()->set_u(u);
  match.mutable_reference_pixel()->set_v(v);
  *match.add_targets() = Frame(0, index);
  *match.add_targets() = Frame(1, FirstFrameIndex(1));
  v1::FindBestMatchResponse matched;
  status = Simple([&](auto* c) { return descriptors_->FindBestMatch(c, match, &matched); });
  ASSERT_TRUE(status.ok()) << status.error_message();
  ASSERT_EQ(matched.matches_size(), 2);
  EXPECT_NEAR(matched.matches(0).distance(), 0.0f, 1e-5);
  ASSERT_EQ(matched.reference_descriptor_size(), 3);
  // The reference descriptor is the tensor's at (u, v).
  float expected[3];
  std::memcpy(expected, tensor.data().data() + ((v * 64) + u) * 3 * 4, sizeof(expected));
  for (int d = 0; d < 3; ++d) EXPECT_FLOAT_EQ(matched.reference_descriptor(d), expected[d]);
  // ... so searching for that raw descriptor gives the same matches.
  v1::FindBestMatchRequest by_descriptor;
  by_descriptor.set_model(model);
  v1::Tensor* reference = by_descriptor.mutable_reference_descriptor();
  reference->add_shape(3);
  reference->set_dtype(v1::DTYPE_FLOAT32);
  reference->set_data(std::string(reinterpret_cast<const char*>(expected), sizeof(expected)));
  *by_descriptor.mutable_targets() = match.targets();
  v1::FindBestMatchResponse again;
  ASSERT_TRUE(
      Simple([&](auto* c) { return descriptors_->FindBestMatch(c, by_descriptor, &again); }).ok());
  for (int i = 0; i < 2; ++i) {
    EXPECT_EQ(again.matches(i).u(), matched.matches(i).u());
    EXPECT_EQ(again.matches(i).v(), matched.matches(i).v());
  }

  auto expect_error = [&](const grpc::Status& s, grpc::StatusCode code, const std::string& text) {
    EXPECT_EQ(s.error_code(), code) << s.error_message();
    EXPECT_NE(s.error_message().find(text), std::string::npos) << s.error_message();
  };
  // Pixel out of range.
  v1::FindBestMatchRequest outside = match;
  outside.mutable_reference_pixel()->set_u(64);
  expect_error(Simple([&](auto* c) { return descriptors_->FindBestMatch(c, outside, &matched); }),
               grpc::StatusCode::INVALID_ARGUMENT, "reference_pixel: pixel (64, 20) outside");
  // Wrong image size, wrong encoding.
  v1::ImageSource short_data = Uploaded(64, 48, 1);
  short_data.mutable_image()->mutable_data()->resize(100);
  expect_error(Compute(model, short_data, &response), grpc::StatusCode::INVALID_ARGUMENT,
               "image.image.data has 100 bytes");
  v1::ImageSource depth = Uploaded(64, 48, 1);
  depth.mutable_image()->set_encoding(v1::Image::ENCODING_DEPTH16_MM);
  expect_error(Compute(model, depth, &response), grpc::StatusCode::INVALID_ARGUMENT,
               "image.image.encoding");
  expect_error(Compute(model, Uploaded(8, 8, 1), &response), grpc::StatusCode::INVALID_ARGUMENT,
               "image.image: size 8x8");
  expect_error(Compute(model, v1::ImageSource(), &response), grpc::StatusCode::INVALID_ARGUMENT,
               "image is required");
  // Unknown or malformed model, scene and frame.
  expect_error(Compute("models/feedfeedfeedfeed", Frame(0, index), &response),
               grpc::StatusCode::NOT_FOUND, "model: model models/feedfeedfeedfeed not found");
  expect_error(Compute("models/../x", Frame(0, index), &response),
               grpc::StatusCode::INVALID_ARGUMENT, "model");
  expect_error(Compute(model, Frame(0, 99999), &response), grpc::StatusCode::NOT_FOUND,
               "image.frame: " + scenes_[0] + " has no frame 99999");
  v1::ImageSource bad_frame;
  bad_frame.set_frame("scenes/box0/frame/1");
  expect_error(Compute(model, bad_frame, &response), grpc::StatusCode::INVALID_ARGUMENT,
               "image.frame");
  bad_frame.set_frame("scenes/nobox/frames/1");
  expect_error(Compute(model, bad_frame, &response), grpc::StatusCode::NOT_FOUND, "image.frame");
  // Reference descriptor of another dimension; bad target; no targets.
  v1::FindBestMatchRequest wrong_dim = by_descriptor;
  wrong_dim.mutable_reference_descriptor()->set_shape(0, 2);
  wrong_dim.mutable_reference_descriptor()->mutable_data()->resize(8);
  expect_error(Simple([&](auto* c) { return descriptors_->FindBestMatch(c, wrong_dim, &matched); }),
               grpc::StatusCode::INVALID_ARGUMENT, "reference_descriptor has 2 values");
  v1::FindBestMatchRequest bad_target = match;
  *bad_target.add_targets() = depth;
  expect_error(
      Simple([&](auto* c) { return descriptors_->FindBestMatch(c, bad_target, &matched); }),
      grpc::StatusCode::INVALID_ARGUMENT, "targets[2].image.encoding");
  v1::FindBestMatchRequest no_targets = match;
  no_targets.clear_targets();
  expect_error(
      Simple([&](auto* c) { return descriptors_->FindBestMatch(c, no_targets, &matched); }),
      grpc::StatusCode::INVALID_ARGUMENT, "targets");
}

TEST_F(TrainingServerTest, SubmitValidatesScenesPresetAndOverrides) {
  auto expect_error = [&](const v1::SubmitTrainingRequest& request, grpc::StatusCode code,
                          const std::string& text) { ExpectSubmitError(request, code, text); };
  v1::SubmitTrainingRequest request = testing::TinyTraining(scenes_, 4);
  request.set_preset("fastest");
  expect_error(request, grpc::StatusCode::INVALID_ARGUMENT, "preset");
  request = testing::TinyTraining({"scenes/nosuchscene"}, 4);
  expect_error(request, grpc::StatusCode::NOT_FOUND, "scenes[0]");
  request = testing::TinyTraining({scenes_[0], "jobs/abc"}, 4);
  expect_error(request, grpc::StatusCode::INVALID_ARGUMENT, "scenes[1]");
  request = testing::TinyTraining({}, 4);
  expect_error(request, grpc::StatusCode::INVALID_ARGUMENT, "scenes");
  request = testing::TinyTraining(scenes_, 4);
  request.mutable_overrides()->set_descriptor_dim(1000);
  expect_error(request, grpc::StatusCode::INVALID_ARGUMENT, "overrides.descriptor_dim");
  request = testing::TinyTraining(scenes_, 4);
  request.mutable_overrides()->set_backbone("vgg");
  expect_error(request, grpc::StatusCode::INVALID_ARGUMENT, "overrides.backbone");
  request = testing::TinyTraining(scenes_, -3);
  expect_error(request, grpc::StatusCode::INVALID_ARGUMENT, "overrides.steps");
  // Data-parallel training needs the shared PostgreSQL queue; this server's is SQLite.
  request = testing::TinyTraining(scenes_, 4);
  request.set_world_size(2);
  expect_error(request, grpc::StatusCode::FAILED_PRECONDITION, "world_size is 2");
  expect_error(request, grpc::StatusCode::FAILED_PRECONDITION, "PostgreSQL");
  request.set_world_size(-1);
  expect_error(request, grpc::StatusCode::INVALID_ARGUMENT, "world_size is -1");
  request.set_world_size(65);
  expect_error(request, grpc::StatusCode::INVALID_ARGUMENT, "world_size is 65");
  request.set_world_size(1);
  request.set_collective_timeout_s(-5);
  expect_error(request, grpc::StatusCode::INVALID_ARGUMENT, "collective_timeout_s is -5");
  request.set_collective_timeout_s(4000);
  expect_error(request, grpc::StatusCode::INVALID_ARGUMENT, "collective_timeout_s");
  // Not a training job.
  v1::GetTrainingRequest get;
  get.set_name("jobs/0123456789abcdef");
  v1::Job job;
  EXPECT_EQ(Simple([&](auto* c) { return training_->GetTraining(c, get, &job); }).error_code(),
            grpc::StatusCode::NOT_FOUND);
  v1::ListJobsResponse all;
  ASSERT_TRUE(Simple([&](auto* c) { return jobs_->ListJobs(c, {}, &all); }).ok());
  EXPECT_EQ(all.jobs_size(), 0);  // nothing was queued
}

// A job fine-tunes from a model the server has (issue 29's base): initial_model in any of the
// model-name forms, resolved to an id when submitted; other networks and unknown models are
// refused before anything is queued.
TEST_F(TrainingServerTest, FineTunesFromAnInitialModelResolvedWhenSubmitted) {
  v1::SubmitTrainingRequest base_request = testing::TinyTraining(scenes_, 2);
  base_request.set_model_name("base");
  const v1::Job base = WaitFor(Submit(base_request).name(), Terminal);
  ASSERT_EQ(base.state(), v1::JOB_STATE_SUCCEEDED) << base.DebugString();
  const std::string base_id = base.training().model().substr(std::string("models/").size());

  auto expect_error = [&](const v1::SubmitTrainingRequest& request, grpc::StatusCode code,
                          const std::string& text) { ExpectSubmitError(request, code, text); };
  v1::SubmitTrainingRequest request = testing::TinyTraining(scenes_, 2);
  request.set_initial_model("models/nosuchmodel");
  expect_error(request, grpc::StatusCode::NOT_FOUND, "initial_model");
  request.set_initial_model("scenes/box0");
  expect_error(request, grpc::StatusCode::INVALID_ARGUMENT, "initial_model");
  request.set_initial_model("models/base");
  request.mutable_overrides()->set_descriptor_dim(4);
  expect_error(request, grpc::StatusCode::INVALID_ARGUMENT, "initial_model");
  expect_error(request, grpc::StatusCode::INVALID_ARGUMENT, "D=3");
  v1::ListTrainingsResponse trainings;
  ASSERT_TRUE(Simple([&](auto* c) { return training_->ListTrainings(c, {}, &trainings); }).ok());
  EXPECT_EQ(trainings.trainings_size(), 1);  // the refused requests queued nothing

  request = testing::TinyTraining(scenes_, 2);
  request.set_initial_model("models/base");
  const v1::Job fine = WaitFor(Submit(request).name(), Terminal);
  ASSERT_EQ(fine.state(), v1::JOB_STATE_SUCCEEDED) << fine.DebugString();
  const std::string fine_id = fine.training().model().substr(std::string("models/").size());
  std::ifstream config(data_dir_ / "models" / fine_id / "config.yaml");
  std::stringstream text;
  text << config.rdbuf();
  EXPECT_NE(text.str().find("initial_weights: "), std::string::npos) << text.str();
  EXPECT_NE(text.str().find(base_id + "/model.pt\n"), std::string::npos) << text.str();
}

TEST_F(TrainingServerTest, ListsCoresPresetTableAndTrainsEveryPreset) {
  v1::ListTrainingPresetsResponse listed;
  ASSERT_TRUE(Simple([&](auto* c) {
                return training_->ListTrainingPresets(c, {}, &listed);
              }).ok());
  const std::vector<training::TrainingPresetInfo>& table = training::TrainingPresets();
  ASSERT_EQ(listed.presets_size(), static_cast<int>(table.size()));
  EXPECT_EQ(listed.default_preset(), "cpu-default");
  for (int i = 0; i < listed.presets_size(); ++i) {
    const v1::TrainingPreset& preset = listed.presets(i);
    EXPECT_EQ(preset.name(), table[i].name);
    EXPECT_EQ(preset.description(), table[i].description);
    EXPECT_EQ(preset.needs_scene_labels(), table[i].needs_scene_labels);
    training::TrainerOptions o;
    ASSERT_TRUE(training::ApplyTrainingPreset(table[i].name, &o).ok());
    EXPECT_EQ(preset.backbone(), model::BackboneName(o.model.backbone)) << preset.name();
    EXPECT_EQ(preset.decoder(), model::DecoderName(o.model.decoder)) << preset.name();
    EXPECT_EQ(preset.descriptor_dim(), o.model.descriptor_dim) << preset.name();
    EXPECT_EQ(preset.image_width(), o.dataset.image_width) << preset.name();
    EXPECT_EQ(preset.image_height(), o.dataset.image_height) << preset.name();
    EXPECT_EQ(preset.crop_width(), o.crop_width) << preset.name();
    EXPECT_EQ(preset.crop_height(), o.crop_height) << preset.name();
    EXPECT_EQ(preset.upsampling(), model::UpsamplingName(o.model.upsampling)) << preset.name();
    EXPECT_EQ(preset.loss(), o.loss.type) << preset.name();
    EXPECT_EQ(preset.steps(), o.steps) << preset.name();
    EXPECT_EQ(preset.pairs_per_step(), o.pairs_per_step) << preset.name();
    EXPECT_DOUBLE_EQ(preset.learning_rate(), o.learning_rate) << preset.name();
    EXPECT_DOUBLE_EQ(preset.cross_object_probability(), o.cross_object_probability);
    EXPECT_DOUBLE_EQ(preset.cross_instance_probability(), o.cross_instance_probability);
  }

  // Every preset is accepted (validated, queued). The multi-object ones, which need the
  // request's scene labels, also train (1 step at 64x48); the others are cancelled (training
  // each for real would take minutes).
  std::vector<std::string> jobs;
  for (const v1::TrainingPreset& preset : listed.presets()) {
    v1::SubmitTrainingRequest request = testing::TinyTraining(scenes_, 1, 1000);
    request.set_preset(preset.name());
    request.mutable_overrides()->set_descriptor_dim(0);  // the preset's
    request.mutable_overrides()->set_backbone("");
    request.add_scene_labels("box");
    request.add_scene_labels("other_box");
    const v1::Job job = Submit(request);
    EXPECT_EQ(job.type(), v1::JOB_TYPE_TRAIN_MODEL) << preset.name();
    jobs.push_back(job.name());
    if (!preset.needs_scene_labels()) {
      v1::CancelTrainingRequest cancel;
      cancel.set_name(job.name());
      v1::Job cancelled;
      EXPECT_TRUE(
          Simple([&](auto* c) { return training_->CancelTraining(c, cancel, &cancelled); }).ok());
    }
  }
  for (size_t i = 0; i < jobs.size(); ++i) {
    const v1::Job done = WaitFor(jobs[i], Terminal);
    EXPECT_EQ(done.state(), listed.presets(i).needs_scene_labels() ? v1::JOB_STATE_SUCCEEDED
                                                                   : v1::JOB_STATE_CANCELLED)
        << listed.presets(i).name() << ": " << done.DebugString();
  }

  // Labels: one per scene, none empty.
  v1::SubmitTrainingRequest request = testing::TinyTraining(scenes_, 2);
  request.set_preset("specific");
  request.add_scene_labels("box");
  v1::Job job;
  grpc::Status status =
      Simple([&](auto* c) { return training_->SubmitTraining(c, request, &job); });
  EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(status.error_message().find("scene_labels: 1 labels for 2 scenes"), std::string::npos)
      << status.error_message();
  request.add_scene_labels("");
  status = Simple([&](auto* c) { return training_->SubmitTraining(c, request, &job); });
  EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(status.error_message().find("scene_labels[1]"), std::string::npos);
}

TEST_F(TrainingServerTest, ListSceneFramesGivesTheSparseIndicesAndWhatEachFrameHas) {
  auto log = scene::SceneLog::Open(data_dir_ / scenes_[0]);
  ASSERT_TRUE(log.ok());
  const std::vector<int> indices = log->FrameIndices();
  ASSERT_GE(indices.size(), 3u);
  fs::remove(log->masks_dir() / (scene::FrameStem(indices[1]) + "_mask.png"));

  v1::ListSceneFramesRequest request;
  request.set_scene(scenes_[0]);
  v1::ListSceneFramesResponse response;
  grpc::Status status =
      Simple([&](auto* c) { return scene_service_->ListSceneFrames(c, request, &response); });
  ASSERT_TRUE(status.ok()) << status.error_message();
  EXPECT_EQ(response.scene(), scenes_[0]);
  ASSERT_EQ(response.frames_size(), static_cast<int>(indices.size()));
  for (int i = 0; i < response.frames_size(); ++i) {
    const v1::SceneFrame& frame = response.frames(i);
    EXPECT_EQ(frame.index(), indices[i]);
    EXPECT_EQ(frame.name(), scenes_[0] + "/frames/" + std::to_string(indices[i]));
    EXPECT_TRUE(frame.has_rgb());
    EXPECT_TRUE(frame.has_depth());
    EXPECT_TRUE(frame.has_rendered_depth());
    EXPECT_EQ(frame.has_mask(), i != 1) << i;
  }
  // Scans keep keyframes: the numbers are not 0, 1, 2, ...
  EXPECT_GT(response.frames(response.frames_size() - 1).index(), response.frames_size() - 1);

  request.set_scene("scenes/nosuchscene");
  status = Simple([&](auto* c) { return scene_service_->ListSceneFrames(c, request, &response); });
  EXPECT_EQ(status.error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_NE(status.error_message().find("scene"), std::string::npos);
  request.set_scene("scenes/../x");
  status = Simple([&](auto* c) { return scene_service_->ListSceneFrames(c, request, &response); });
  EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(status.error_message().find("scene"), std::string::npos);
}

TEST_F(TrainingServerTest, RunningModelIsNotServedInteractiveCallsDoNotWaitAndCancelCleansUp) {
  const std::string ready = TrainTinyModel();
  ASSERT_FALSE(ready.empty());
  const v1::Job long_job = Submit(testing::TinyTraining(scenes_, 100000, 1000));
  WaitFor(long_job.name(), AtStep(1));
  const std::string id = long_job.name().substr(std::string("jobs/").size());
  const std::string not_ready = "models/" + id;

  // The training model is not served.
  v1::GetModelRequest get;
  get.set_name(not_ready);
  v1::Model model;
  grpc::Status status = Simple([&](auto* c) { return models_->GetModel(c, get, &model); });
  EXPECT_EQ(status.error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  EXPECT_NE(status.error_message().find("not ready"), std::string::npos) << status.error_message();
  EXPECT_NE(status.error_message().find(long_job.name()), std::string::npos);
  v1::ComputeDescriptorsResponse response;
  status = Compute(not_ready, Frame(0, FirstFrameIndex(0)), &response);
  EXPECT_EQ(status.error_code(), grpc::StatusCode::FAILED_PRECONDITION) << status.error_message();
  v1::ListModelsResponse listed;
  ASSERT_TRUE(Simple([&](auto* c) { return models_->ListModels(c, {}, &listed); }).ok());
  EXPECT_EQ(listed.models_size(), 1);

  // The ready model answers while training runs, every call well within a training step's time
  // budget (each call computes one 64x48 descriptor image).
  for (int i = 0; i < 5; ++i) {
    const auto start = std::chrono::steady_clock::now();
    status = Compute(ready, Frame(0, FirstFrameIndex(0)), &response);
    ASSERT_TRUE(status.ok()) << status.error_message();
    EXPECT_LT(std::chrono::steady_clock::now() - start, std::chrono::seconds(10));
  }
  EXPECT_EQ(GetTraining(long_job.name()).state(), v1::JOB_STATE_RUNNING);

  v1::CancelTrainingRequest cancel;
  cancel.set_name(long_job.name());
  v1::Job job;
  ASSERT_TRUE(Simple([&](auto* c) { return training_->CancelTraining(c, cancel, &job); }).ok());
  const v1::Job ended = WaitFor(long_job.name(), Terminal);
  EXPECT_EQ(ended.state(), v1::JOB_STATE_CANCELLED);
  EXPECT_EQ(Simple([&](auto* c) { return models_->GetModel(c, get, &model); }).error_code(),
            grpc::StatusCode::NOT_FOUND);
  EXPECT_FALSE(fs::exists(data_dir_ / "models" / (".training-" + id)));
  EXPECT_FALSE(fs::exists(data_dir_ / "models" / id));
}

TEST_F(TrainingServerTest, GracefulRestartQueuesTheRunningTrainingAndItResumes) {
  const v1::Job job = Submit(testing::TinyTraining(scenes_, 12, 2));
  WaitFor(job.name(), AtStep(3));
  server_->Shutdown(milliseconds(200));
  server_.reset();
  StartServer();
  const v1::Job done = WaitFor(job.name(), Terminal);
  ASSERT_EQ(done.state(), v1::JOB_STATE_SUCCEEDED) << done.DebugString();
  EXPECT_GE(done.training().resumed_from_step(), 2);
  EXPECT_EQ(done.training().steps(), 12);
  v1::GetModelRequest get;
  get.set_name(done.training().model());
  v1::Model model;
  ASSERT_TRUE(Simple([&](auto* c) { return models_->GetModel(c, get, &model); }).ok());
  EXPECT_EQ(model.steps(), 12);
}

}  // namespace
}  // namespace don::server
