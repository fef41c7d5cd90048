// Limits an outside client found missing (issue 30): one server per port (SO_REUSEPORT off),
// strict --address parsing, no unauthenticated remote address by accident, and a per-client cap
// on WatchJob streams.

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
#include "server/log.h"
#include "server/server.h"
#include "tests/server/server_process.h"

namespace don::server {
namespace {
namespace fs = std::filesystem;
using std::chrono::milliseconds;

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
  options.max_watch_streams_per_client = 2;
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

}  // namespace
}  // namespace don::server
