// Limits an outside client found missing (issue 30): one server per port (SO_REUSEPORT off),
// strict --address parsing, no unauthenticated remote address by accident, and caps on the
// watch streams (server-wide and per client, WatchJob and WatchTraining together).

#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <memory>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "proto/don/v1/jobs.grpc.pb.h"
#include "proto/don/v1/scenes.grpc.pb.h"
#include "proto/don/v1/training.grpc.pb.h"
#include "server/log.h"
#include "server/server.h"
#include "tests/server/server_process.h"

namespace don::server {
namespace {
namespace fs = std::filesystem;
using std::chrono::milliseconds;

void ExpectError(const grpc::Status& status, grpc::StatusCode code, const std::string& words) {
  EXPECT_EQ(status.error_code(), code) << status.error_message();
  EXPECT_NE(status.error_message().find(words), std::string::npos)
      << "\"" << status.error_message() << "\" does not mention \"" << words << "\"";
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

}  // namespace
}  // namespace don::server
