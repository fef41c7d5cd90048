// Limits an outside client found missing (issue 30): one server per port (SO_REUSEPORT off),
// strict --address parsing, no unauthenticated remote address by accident, caps on the watch
// streams (server-wide and per client, WatchJob and WatchTraining together), a pixel cap on
// uploaded images of every descriptor call, strict frame names and finite reference
// descriptors.

#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <memory>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "core/scene/scene_log.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "proto/don/v1/descriptors.grpc.pb.h"
#include "proto/don/v1/grasping.grpc.pb.h"
#include "proto/don/v1/jobs.grpc.pb.h"
#include "proto/don/v1/scenes.grpc.pb.h"
#include "proto/don/v1/training.grpc.pb.h"
#include "server/log.h"
#include "server/server.h"
#include "tests/server/server_process.h"
#include "tests/server/training_fixture.h"

namespace don::server {
namespace {
namespace fs = std::filesystem;
using std::chrono::milliseconds;

void ExpectError(const grpc::Status& status, grpc::StatusCode code, const std::string& words) {
  EXPECT_EQ(status.error_code(), code) << status.error_message();
  EXPECT_NE(status.error_message().find(words), std::string::npos)
      << "\"" << status.error_message() << "\" does not mention \"" << words << "\"";
}

std::string ReadFile(const fs::path& path) {
  std::stringstream text;
  text << std::ifstream(path).rdbuf();
  return text.str();
}

// A job that runs for a while (two long scans), to watch.
v1::Job StartLongJob(const std::shared_ptr<grpc::Channel>& channel) {
  auto scenes = v1::SceneService::NewStub(channel);
  v1::CollectScenesRequest collect;
  collect.add_objects("mug");
  collect.set_scene_count(2);
  collect.set_scan_duration_s(20);
  collect.set_seed(3);
  v1::Job job;
  grpc::ClientContext context;
  const grpc::Status status = scenes->CollectScenes(&context, collect, &job);
  EXPECT_TRUE(status.ok()) << status.error_message();
  return job;
}

void CancelJob(const std::shared_ptr<grpc::Channel>& channel, const std::string& name) {
  auto jobs = v1::JobService::NewStub(channel);
  grpc::ClientContext context;
  v1::CancelJobRequest cancel;
  cancel.set_name(name);
  v1::Job job;
  jobs->CancelJob(&context, cancel, &job);
}

// An open WatchJob or WatchTraining stream.
struct Stream {
  grpc::ClientContext context;
  std::unique_ptr<grpc::ClientReader<v1::Job>> reader;
  ~Stream() {
    if (reader) {
      context.TryCancel();
      reader->Finish();
    }
  }
};

// Opens a WatchJob stream on job `name` and reads its first update; false if there is none.
bool OpenWatch(v1::JobService::Stub& jobs, const std::string& name,
               std::vector<std::unique_ptr<Stream>>* open) {
  v1::WatchJobRequest watch;
  watch.set_name(name);
  open->push_back(std::make_unique<Stream>());
  open->back()->reader = jobs.WatchJob(&open->back()->context, watch);
  v1::Job update;
  return open->back()->reader->Read(&update);
}

// The status a stream that is refused at once ends with.
grpc::Status Refused(grpc::ClientReader<v1::Job>& reader) {
  v1::Job update;
  EXPECT_FALSE(reader.Read(&update));
  return reader.Finish();
}

class LimitsTest : public ::testing::Test {
 protected:
  void SetUp() override {
    SetLoggingEnabled(false);
    base_ = fs::temp_directory_path() /
            ("don_limits_test_" + std::to_string(getpid()) + "_" +
             ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(base_);
    fs::create_directories(base_);
  }
  void TearDown() override { fs::remove_all(base_); }

  ServerOptions Options(const std::string& name) const {
    ServerOptions options;
    options.address = "127.0.0.1:0";
    options.data_dir = base_ / name;
    options.camera_scale = 0.25;
    options.metrics_address = "";
    return options;
  }

  fs::path base_;
};

TEST_F(LimitsTest, ASecondServerOnTheSamePortFailsToStartSayingThePortIsInUse) {
  auto first = DonServer::Start(Options("first"));
  ASSERT_TRUE(first.ok()) << first.status();
  ServerOptions second_options = Options("second");
  second_options.address = "127.0.0.1:" + std::to_string((*first)->port());
  const auto second = DonServer::Start(second_options);
  EXPECT_EQ(second.status().code(), absl::StatusCode::kUnavailable);
  EXPECT_NE(second.status().message().find("in use"), std::string::npos) << second.status();
  EXPECT_NE(second.status().message().find(second_options.address), std::string::npos);
  (*first)->Shutdown(milliseconds(0));
}

TEST_F(LimitsTest, AnAddressWithAPortOutOfRangeIsABadFlagNamingIt) {
  const fs::path log = base_ / "server.log";
  testing::ServerProcess process(base_ / "data", log, {"--address=127.0.0.1:99999"});
  EXPECT_EQ(process.port(), 0);
  EXPECT_EQ(process.exit_status(), 2);
  std::stringstream text;
  text << std::ifstream(log).rdbuf();
  EXPECT_NE(text.str().find("--address=127.0.0.1:99999: port 99999 is outside [0, 65535]"),
            std::string::npos)
      << text.str();
}

TEST_F(LimitsTest, ANonLoopbackAddressNeedsATokenTlsOrAnExplicitAllowance) {
  ServerOptions options = Options("remote");
  options.address = "0.0.0.0:0";
  const auto refused = DonServer::Start(options);
  EXPECT_EQ(refused.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(refused.status().message().find("--allow_insecure_remote"), std::string::npos)
      << refused.status();
  EXPECT_NE(refused.status().message().find("--token_file"), std::string::npos);

  options.allow_insecure_remote = true;
  auto allowed = DonServer::Start(options);
  ASSERT_TRUE(allowed.ok()) << allowed.status();
  (*allowed)->Shutdown(milliseconds(0));
  allowed->reset();

  options.allow_insecure_remote = false;
  options.security.token = "0123456789abcdef0123456789abcdef";
  auto with_token = DonServer::Start(options);
  ASSERT_TRUE(with_token.ok()) << with_token.status();
  (*with_token)->Shutdown(milliseconds(0));
}

TEST_F(LimitsTest, WatchJobStreamsPastThePerClientCapAreResourceExhausted) {
  ServerOptions options = Options("watch");
  options.watch_streams.max_streams_per_client = 2;
  auto server = DonServer::Start(options);
  ASSERT_TRUE(server.ok()) << server.status();
  auto channel = grpc::CreateChannel("127.0.0.1:" + std::to_string((*server)->port()),
                                     grpc::InsecureChannelCredentials());
  auto scenes = v1::SceneService::NewStub(channel);
  auto jobs = v1::JobService::NewStub(channel);
  // A job that runs for a while: two long scans.
  v1::CollectScenesRequest collect;
  collect.add_objects("mug");
  collect.set_scene_count(2);
  collect.set_scan_duration_s(20);
  collect.set_seed(3);
  v1::Job job;
  {
    grpc::ClientContext context;
    const grpc::Status status = scenes->CollectScenes(&context, collect, &job);
    ASSERT_TRUE(status.ok()) << status.error_message();
  }
  v1::WatchJobRequest watch;
  watch.set_name(job.name());

  struct Stream {
    grpc::ClientContext context;
    std::unique_ptr<grpc::ClientReader<v1::Job>> reader;
  };
  std::vector<std::unique_ptr<Stream>> open;
  for (int i = 0; i < 2; ++i) {
    open.push_back(std::make_unique<Stream>());
    open.back()->reader = jobs->WatchJob(&open.back()->context, watch);
    v1::Job update;
    ASSERT_TRUE(open.back()->reader->Read(&update)) << "stream " << i;  // the current state
  }
  // A third connection from the same host counts against the same cap.
  auto other_channel = grpc::CreateCustomChannel(
      "127.0.0.1:" + std::to_string((*server)->port()), grpc::InsecureChannelCredentials(),
      [] {
        grpc::ChannelArguments arguments;
        arguments.SetInt("don.test.distinct_connection", 1);
        return arguments;
      }());
  auto other_jobs = v1::JobService::NewStub(other_channel);
  {
    grpc::ClientContext context;
    auto reader = other_jobs->WatchJob(&context, watch);
    v1::Job update;
    EXPECT_FALSE(reader->Read(&update));
    const grpc::Status status = reader->Finish();
    EXPECT_EQ(status.error_code(), grpc::RESOURCE_EXHAUSTED) << status.error_message();
    EXPECT_NE(status.error_message().find("2 watch streams"), std::string::npos)
        << status.error_message();
  }

  // Closing one gives its place back (the server notices within its 200 ms poll).
  open[0]->context.TryCancel();
  open[0]->reader->Finish();
  bool reopened = false;
  for (int attempt = 0; attempt < 50 && !reopened; ++attempt) {
    grpc::ClientContext context;
    auto reader = jobs->WatchJob(&context, watch);
    v1::Job update;
    reopened = reader->Read(&update);
    context.TryCancel();
    reader->Finish();
    if (!reopened) std::this_thread::sleep_for(milliseconds(100));
  }
  EXPECT_TRUE(reopened);

  for (auto& stream : open) stream->context.TryCancel();
  for (size_t i = 1; i < open.size(); ++i) open[i]->reader->Finish();
  {
    grpc::ClientContext context;
    v1::CancelJobRequest cancel;
    cancel.set_name(job.name());
    jobs->CancelJob(&context, cancel, &job);
  }
  (*server)->Shutdown(milliseconds(100));
}

TEST_F(LimitsTest, ASecondDonServerProcessOnTheSamePortExitsSayingThePortIsInUse) {
  testing::ServerProcess first(base_ / "first", base_ / "first.log");
  ASSERT_NE(first.port(), 0) << ReadFile(base_ / "first.log");
  // A later --address overrides ServerProcess's own 127.0.0.1:0.
  testing::ServerProcess second(base_ / "second", base_ / "second.log",
                                {"--address=" + first.address()});
  EXPECT_EQ(second.port(), 0);
  EXPECT_EQ(second.exit_status(), 1);
  const std::string log = ReadFile(base_ / "second.log");
  EXPECT_NE(log.find("cannot listen on " + first.address() + ": the port is in use"),
            std::string::npos)
      << log;
  // The first server still answers.
  auto jobs = v1::JobService::NewStub(first.Channel());
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
  v1::ListJobsRequest list;
  v1::ListJobsResponse listed;
  EXPECT_TRUE(jobs->ListJobs(&context, list, &listed).ok());
}

TEST_F(LimitsTest, ABareAllowInsecureRemoteFlagLetsANonLoopbackAddressStartWithAWarning) {
  {
    testing::ServerProcess refused(base_ / "refused", base_ / "refused.log",
                                   {"--address=0.0.0.0:0"});
    EXPECT_EQ(refused.port(), 0);
    EXPECT_NE(refused.exit_status(), 0);
    const std::string log = ReadFile(base_ / "refused.log");
    EXPECT_NE(log.find("--address=0.0.0.0:0 is not a loopback address"), std::string::npos)
        << log;
    EXPECT_NE(log.find("--allow_insecure_remote"), std::string::npos) << log;
  }
  testing::ServerProcess allowed(base_ / "allowed", base_ / "allowed.log",
                                 {"--address=0.0.0.0:0", "--allow_insecure_remote"});
  EXPECT_NE(allowed.port(), 0) << ReadFile(base_ / "allowed.log");
  const std::string log = ReadFile(base_ / "allowed.log");
  EXPECT_NE(log.find("insecure_remote_address"), std::string::npos) << log;
  EXPECT_NE(log.find("level=warning"), std::string::npos) << log;
}

TEST_F(LimitsTest, WatchStreamsPastTheServerWideCapAreResourceExhausted) {
  ServerOptions options = Options("total");
  options.watch_streams.max_streams = 2;
  options.watch_streams.max_streams_per_client = 16;
  auto server = DonServer::Start(options);
  ASSERT_TRUE(server.ok()) << server.status();
  auto channel = grpc::CreateChannel("127.0.0.1:" + std::to_string((*server)->port()),
                                     grpc::InsecureChannelCredentials());
  auto jobs = v1::JobService::NewStub(channel);
  const v1::Job job = StartLongJob(channel);
  {
    std::vector<std::unique_ptr<Stream>> open;
    ASSERT_TRUE(OpenWatch(*jobs, job.name(), &open));
    ASSERT_TRUE(OpenWatch(*jobs, job.name(), &open));
    v1::WatchJobRequest watch;
    watch.set_name(job.name());
    grpc::ClientContext context;
    auto reader = jobs->WatchJob(&context, watch);
    ExpectError(Refused(*reader), grpc::RESOURCE_EXHAUSTED,
                "the server already has 2 watch streams open");
    grpc::ClientContext again;
    reader = jobs->WatchJob(&again, watch);
    ExpectError(Refused(*reader), grpc::RESOURCE_EXHAUSTED, "--max_watch_streams=2");
  }
  CancelJob(channel, job.name());
  (*server)->Shutdown(milliseconds(100));
}

TEST_F(LimitsTest, WatchTrainingStreamsCountAgainstTheSameCapsAsWatchJob) {
  ServerOptions options = Options("training");
  options.watch_streams.max_streams_per_client = 1;
  auto server = DonServer::Start(options);
  ASSERT_TRUE(server.ok()) << server.status();
  auto channel = grpc::CreateChannel("127.0.0.1:" + std::to_string((*server)->port()),
                                     grpc::InsecureChannelCredentials());
  auto jobs = v1::JobService::NewStub(channel);
  auto training = v1::TrainingService::NewStub(channel);
  const v1::Job job = StartLongJob(channel);
  v1::WatchTrainingRequest watch_training;
  watch_training.set_name(job.name());
  {
    std::vector<std::unique_ptr<Stream>> open;
    ASSERT_TRUE(OpenWatch(*jobs, job.name(), &open));
    grpc::ClientContext context;
    auto reader = training->WatchTraining(&context, watch_training);
    const grpc::Status refused = Refused(*reader);
    ExpectError(refused, grpc::RESOURCE_EXHAUSTED, "1 watch streams open");
    ExpectError(refused, grpc::RESOURCE_EXHAUSTED, "--max_watch_streams_per_client=1");
  }
  // With the WatchJob stream closed (the server notices within its 200 ms poll) the same call
  // gets past the cap and is answered on its merits: the job is not a training job.
  grpc::Status status;
  for (int attempt = 0; attempt < 50; ++attempt) {
    grpc::ClientContext context;
    auto reader = training->WatchTraining(&context, watch_training);
    status = Refused(*reader);
    if (status.error_code() != grpc::RESOURCE_EXHAUSTED) break;
    std::this_thread::sleep_for(milliseconds(100));
  }
  ExpectError(status, grpc::NOT_FOUND, "not a training job");
  CancelJob(channel, job.name());
  (*server)->Shutdown(milliseconds(100));
}

// A server with a tiny trained model (ResNet-18 at 64x48: a pixel cap of 4 x 64 x 48 = 12288
// at the default factor) on one imported 64x48 scene.
class LimitsModelTest : public LimitsTest {
 protected:
  void SetUp() override {
    LimitsTest::SetUp();
    data_dir_ = base_ / "data";
    scenes_ = testing::ImportProcessedScenes(data_dir_, 1);
    ASSERT_EQ(scenes_.size(), 1u);
    StartServer(4);
    v1::Job job;
    {
      grpc::ClientContext context;
      const grpc::Status submitted =
          training_->SubmitTraining(&context, testing::TinyTraining(scenes_, 2), &job);
      ASSERT_TRUE(submitted.ok()) << submitted.error_message();
    }
    for (int i = 0; i < 12000 && job.state() < v1::JOB_STATE_SUCCEEDED; ++i) {
      std::this_thread::sleep_for(milliseconds(10));
      grpc::ClientContext context;
      v1::GetTrainingRequest get;
      get.set_name(job.name());
      ASSERT_TRUE(training_->GetTraining(&context, get, &job).ok());
    }
    ASSERT_EQ(job.state(), v1::JOB_STATE_SUCCEEDED) << job.DebugString();
    model_ = job.training().model();
    auto log = scene::SceneLog::Open(data_dir_ / scenes_[0]);
    ASSERT_TRUE(log.ok()) << log.status();
    frame_ = log->FrameIndices().front();
  }
  void TearDown() override {
    StopServer();
    LimitsTest::TearDown();
  }

  void StartServer(double max_image_pixels_factor) {
    ServerOptions options = Options("unused");
    options.data_dir = data_dir_;
    options.max_image_pixels_factor = max_image_pixels_factor;
    auto server = DonServer::Start(options);
    ASSERT_TRUE(server.ok()) << server.status();
    server_ = std::move(*server);
    grpc::ChannelArguments arguments;
    arguments.SetMaxSendMessageSize(64 << 20);
    auto channel = grpc::CreateCustomChannel("127.0.0.1:" + std::to_string(server_->port()),
                                             grpc::InsecureChannelCredentials(), arguments);
    training_ = v1::TrainingService::NewStub(channel);
    descriptors_ = v1::DescriptorService::NewStub(channel);
    grasping_ = v1::GraspingService::NewStub(channel);
  }
  void StopServer() {
    if (server_) server_->Shutdown(milliseconds(100));
    server_.reset();
  }

  // An upload that says it is width x height; `data_bytes` < 0: the right size, grey.
  static v1::ImageSource Upload(int width, int height, int64_t data_bytes = -1) {
    v1::ImageSource source;
    v1::Image* image = source.mutable_image();
    image->set_width(width);
    image->set_height(height);
    image->set_encoding(v1::Image::ENCODING_RGB8);
    const int64_t bytes = data_bytes >= 0 ? data_bytes : int64_t{width} * height * 3;
    image->set_data(std::string(static_cast<size_t>(bytes), static_cast<char>(120)));
    return source;
  }
  static v1::ImageSource Frame(const std::string& name) {
    v1::ImageSource source;
    source.set_frame(name);
    return source;
  }
  std::string FrameName(const std::string& index) const {
    return scenes_[0] + "/frames/" + index;
  }

  grpc::Status Compute(const v1::ImageSource& image) {
    v1::ComputeDescriptorsRequest request;
    request.set_model(model_);
    *request.mutable_image() = image;
    v1::ComputeDescriptorsResponse response;
    grpc::ClientContext context;
    return descriptors_->ComputeDescriptors(&context, request, &response);
  }
  grpc::Status Match(const v1::FindBestMatchRequest& request) {
    v1::FindBestMatchResponse response;
    grpc::ClientContext context;
    return descriptors_->FindBestMatch(&context, request, &response);
  }
  v1::FindBestMatchRequest MatchRequest(const v1::ImageSource& reference,
                                        const std::vector<v1::ImageSource>& targets) const {
    v1::FindBestMatchRequest request;
    request.set_model(model_);
    *request.mutable_reference_pixel()->mutable_image() = reference;
    request.mutable_reference_pixel()->set_u(1);
    request.mutable_reference_pixel()->set_v(1);
    for (const v1::ImageSource& target : targets) *request.add_targets() = target;
    return request;
  }
  grpc::Status SetReference(const v1::ImageSource& image) {
    v1::SetReferenceRequest request;
    request.set_model(model_);
    *request.mutable_image() = image;
    request.set_u(1);
    request.set_v(1);
    v1::Reference reference;
    grpc::ClientContext context;
    return grasping_->SetReference(&context, request, &reference);
  }

  fs::path data_dir_;
  std::vector<std::string> scenes_;
  std::string model_;
  int frame_ = 0;
  std::unique_ptr<DonServer> server_;
  std::unique_ptr<v1::TrainingService::Stub> training_;
  std::unique_ptr<v1::DescriptorService::Stub> descriptors_;
  std::unique_ptr<v1::GraspingService::Stub> grasping_;
};

TEST_F(LimitsModelTest, UploadsPastThePixelCapAreInvalidArgumentInEveryDescriptorCall) {
  const v1::ImageSource at_cap = Upload(128, 96), over = Upload(129, 96);
  EXPECT_TRUE(Compute(at_cap).ok());
  const std::string numbers = "a 129x96 image has 12384 pixels, more than the 12288 this model "
                              "accepts (4 x its 64x48 training resolution)";
  ExpectError(Compute(over), grpc::INVALID_ARGUMENT, "image.image: " + numbers);
  ExpectError(Compute(over), grpc::INVALID_ARGUMENT, "--max_image_pixels_factor=4");

  EXPECT_TRUE(Match(MatchRequest(at_cap, {at_cap, at_cap})).ok());
  ExpectError(Match(MatchRequest(at_cap, {at_cap, over})), grpc::INVALID_ARGUMENT,
              "targets[1].image: " + numbers);
  ExpectError(Match(MatchRequest(over, {at_cap})), grpc::INVALID_ARGUMENT,
              "reference_pixel.image.image: " + numbers);

  EXPECT_TRUE(SetReference(at_cap).ok());
  ExpectError(SetReference(over), grpc::INVALID_ARGUMENT, "image.image: " + numbers);

  // The check reads the declared size only, before the bytes: a 4096x4096 image that brings 3
  // bytes is refused for its pixels, not for its data.
  const v1::ImageSource claimed = Upload(4096, 4096, 3);
  for (const grpc::Status& status :
       {Compute(claimed), Match(MatchRequest(at_cap, {claimed})), SetReference(claimed)}) {
    ExpectError(status, grpc::INVALID_ARGUMENT, "a 4096x4096 image has 16777216 pixels");
  }
  // A whole 4096x4096 upload (48 MB) is refused too.
  ExpectError(Match(MatchRequest(at_cap, {Upload(4096, 4096)})), grpc::INVALID_ARGUMENT,
              "targets[0].image: a 4096x4096 image has 16777216 pixels");
}

TEST_F(LimitsModelTest, ThePixelCapFactorIsTheServers) {
  StopServer();
  StartServer(1);  // the same data directory and model
  EXPECT_TRUE(Compute(Upload(64, 48)).ok());
  ExpectError(Compute(Upload(64, 49)), grpc::INVALID_ARGUMENT,
              "a 64x49 image has 3136 pixels, more than the 3072 this model accepts (1 x its "
              "64x48 training resolution)");
  // Stored frames are the server's own and are not capped.
  EXPECT_TRUE(Compute(Frame(FrameName(std::to_string(frame_)))).ok());
}

TEST_F(LimitsModelTest, FrameNamesWithASignSpacesOrLeadingZerosAreInvalidArgument) {
  const std::string index = std::to_string(frame_);
  EXPECT_TRUE(Compute(Frame(FrameName(index))).ok());
  for (const std::string& bad : std::vector<std::string>{" " + index, "+" + index, index + " ",
                                                          "0" + index, "-0", "0x1", "",
                                                          index + "/", "1e1"}) {
    ExpectError(Compute(Frame(FrameName(bad))), grpc::INVALID_ARGUMENT, "image.frame");
    ExpectError(SetReference(Frame(FrameName(bad))), grpc::INVALID_ARGUMENT, "image.frame");
  }
  ExpectError(Compute(Frame(FrameName("+1"))), grpc::INVALID_ARGUMENT, "is not a frame name");
}

TEST_F(LimitsModelTest, NonFiniteReferenceDescriptorsAreInvalidArgumentNamingTheField) {
  v1::FindBestMatchRequest request;
  request.set_model(model_);
  *request.add_targets() = Upload(64, 48);
  const auto with_reference = [&request](std::vector<float> values) {
    v1::Tensor* tensor = request.mutable_reference_descriptor();
    tensor->set_dtype(v1::DTYPE_FLOAT32);
    tensor->clear_shape();
    tensor->add_shape(static_cast<int64_t>(values.size()));
    tensor->set_data(std::string(reinterpret_cast<const char*>(values.data()),
                                 values.size() * sizeof(float)));
    return request;
  };
  EXPECT_TRUE(Match(with_reference({0.1f, 0.2f, 0.3f})).ok());
  ExpectError(Match(with_reference({0.1f, std::nanf(""), 0.3f})), grpc::INVALID_ARGUMENT,
              "reference_descriptor: value [1] of 3 is nan");
  ExpectError(Match(with_reference({0.1f, 0.2f, INFINITY})), grpc::INVALID_ARGUMENT,
              "reference_descriptor: value [2] of 3 is inf");
  ExpectError(Match(with_reference({-INFINITY, 0.2f, 0.3f})), grpc::INVALID_ARGUMENT,
              "reference_descriptor: value [0] of 3 is -inf");
}

}  // namespace
}  // namespace don::server
