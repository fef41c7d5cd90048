// The Prometheus endpoint (server/metrics.h): a real DonServer on loopback, called over gRPC,
// then /metrics scraped over HTTP; counters must move by exactly the calls made, and the
// exposition must pass `promtool check metrics` (Debian package `prometheus`).

#include "server/metrics.h"

#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <thread>

#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "proto/don/v1/descriptors.grpc.pb.h"
#include "proto/don/v1/jobs.grpc.pb.h"
#include "proto/don/v1/training.grpc.pb.h"
#include "server/log.h"
#include "server/server.h"
#include "tests/server/metrics_scrape.h"
#include "tests/server/server_process.h"
#include "tests/server/training_fixture.h"

namespace don::server {
namespace {
namespace fs = std::filesystem;
using std::chrono::milliseconds;
using testing::Body;
using testing::HttpGet;
using testing::ParseExposition;
using testing::PromtoolCheck;
using testing::Sample;
using testing::Value;

class MetricsTest : public ::testing::Test {
 protected:
  void SetUp() override {
    SetLoggingEnabled(false);
    data_dir_ = fs::temp_directory_path() /
                ("don_metrics_test_" + std::to_string(getpid()) + "_" +
                 ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(data_dir_);
  }
  void TearDown() override {
    if (server_) server_->Shutdown(milliseconds(100));
    server_.reset();
    fs::remove_all(data_dir_);
  }

  void StartServer(const DescriptorBatcherOptions& batching = {}) {
    ServerOptions options;
    options.descriptor_batching = batching;
    options.address = "127.0.0.1:0";
    options.data_dir = data_dir_;
    options.camera_scale = 0.25;
    options.metrics_address = "127.0.0.1:0";
    auto server = DonServer::Start(options);
    ASSERT_TRUE(server.ok()) << server.status();
    server_ = std::move(*server);
    ASSERT_GT(server_->metrics_port(), 0);
    auto channel = grpc::CreateChannel("127.0.0.1:" + std::to_string(server_->port()),
                                       grpc::InsecureChannelCredentials());
    jobs_ = v1::JobService::NewStub(channel);
    training_ = v1::TrainingService::NewStub(channel);
    descriptors_ = v1::DescriptorService::NewStub(channel);
  }

  std::string Scrape() {
    const std::string response = HttpGet(server_->metrics_port(), "/metrics");
    EXPECT_EQ(response.rfind("HTTP/1.1 200 OK\r\n", 0), 0u) << response.substr(0, 200);
    return Body(response);
  }

  grpc::StatusCode GetJob(const std::string& name) {
    grpc::ClientContext context;
    v1::GetJobRequest request;
    request.set_name(name);
    v1::Job job;
    return jobs_->GetJob(&context, request, &job).error_code();
  }
  grpc::StatusCode ListJobs() {
    grpc::ClientContext context;
    v1::ListJobsRequest request;
    v1::ListJobsResponse response;
    return jobs_->ListJobs(&context, request, &response).error_code();
  }

  fs::path data_dir_;
  std::unique_ptr<DonServer> server_;
  std::unique_ptr<v1::JobService::Stub> jobs_;
  std::unique_ptr<v1::TrainingService::Stub> training_;
  std::unique_ptr<v1::DescriptorService::Stub> descriptors_;
};

const std::map<std::string, std::string> kGetJobNotFound = {
    {"method", "/don.v1.JobService/GetJob"}, {"code", "NOT_FOUND"}};
const std::map<std::string, std::string> kListJobsOk = {
    {"method", "/don.v1.JobService/ListJobs"}, {"code", "OK"}};

TEST_F(MetricsTest, RpcCountersMoveByTheCallsMadeByMethodAndCode) {
  StartServer();
  for (int i = 0; i < 3; ++i) EXPECT_EQ(GetJob("jobs/nope" + std::to_string(i)), grpc::NOT_FOUND);
  for (int i = 0; i < 2; ++i) EXPECT_EQ(ListJobs(), grpc::OK);
  EXPECT_EQ(GetJob("not-a-job-name"), grpc::INVALID_ARGUMENT);

  const std::string first_text = Scrape();
  const std::vector<Sample> first = ParseExposition(first_text);
  EXPECT_EQ(Value(first, "don_rpc_requests_total", kGetJobNotFound), 3);
  EXPECT_EQ(Value(first, "don_rpc_requests_total", kListJobsOk), 2);
  EXPECT_EQ(Value(first, "don_rpc_requests_total",
                  {{"method", "/don.v1.JobService/GetJob"}, {"code", "INVALID_ARGUMENT"}}),
            1);
  EXPECT_EQ(Value(first, "don_rpc_duration_seconds_count", kGetJobNotFound), 3);
  const double sum = Value(first, "don_rpc_duration_seconds_sum", kGetJobNotFound);
  EXPECT_GT(sum, 0);
  EXPECT_LT(sum, 10);
  EXPECT_EQ(Value(first, "don_rpc_duration_seconds_bucket",
                  {{"method", "/don.v1.JobService/GetJob"}, {"code", "NOT_FOUND"}, {"le", "+Inf"}}),
            3);
  // The queue and the cache are there, empty.
  EXPECT_EQ(Value(first, "don_model_cache_resident_models"), 0);
  EXPECT_EQ(Value(first, "don_model_cache_loads_total"), 0);

  // Exactly one more call moves exactly one counter by one.
  EXPECT_EQ(ListJobs(), grpc::OK);
  const std::vector<Sample> second = ParseExposition(Scrape());
  EXPECT_EQ(Value(second, "don_rpc_requests_total", kListJobsOk), 3);
  EXPECT_EQ(Value(second, "don_rpc_requests_total", kGetJobNotFound), 3);

  // Anything but GET /metrics is not served.
  EXPECT_EQ(HttpGet(server_->metrics_port(), "/").rfind("HTTP/1.1 404", 0), 0u);

  const std::string check = PromtoolCheck(first_text, data_dir_);
  if (check == "skip") GTEST_SKIP() << "promtool not installed (Debian package prometheus)";
  EXPECT_EQ(check, "") << first_text;
}

TEST_F(MetricsTest, TrainingProgressJobCountsAndModelCacheAreVisible) {
  const std::vector<std::string> scenes = testing::ImportProcessedScenes(data_dir_, 2);
  ASSERT_EQ(scenes.size(), 2u);
  DescriptorBatcherOptions batching;
  batching.max_batch = 8;
  batching.max_delay = milliseconds(300);  // the concurrent calls below arrive well within it
  StartServer(batching);
  v1::Job job;
  {
    grpc::ClientContext context;
    ASSERT_TRUE(
        training_->SubmitTraining(&context, testing::TinyTraining(scenes, 3), &job).ok());
  }
  for (int i = 0; i < 12000 && job.state() < v1::JOB_STATE_SUCCEEDED; ++i) {
    std::this_thread::sleep_for(milliseconds(10));
    grpc::ClientContext context;
    v1::GetJobRequest request;
    request.set_name(job.name());
    ASSERT_TRUE(jobs_->GetJob(&context, request, &job).ok());
  }
  ASSERT_EQ(job.state(), v1::JOB_STATE_SUCCEEDED) << job.DebugString();
  v1::ComputeDescriptorsRequest compute;
  compute.set_model(job.training().model());
  v1::Image* image = compute.mutable_image()->mutable_image();
  image->set_width(64);
  image->set_height(48);
  image->set_encoding(v1::Image::ENCODING_RGB8);
  image->set_data(std::string(64 * 48 * 3, static_cast<char>(120)));
  {
    v1::ComputeDescriptorsResponse response;
    grpc::ClientContext context;
    const grpc::Status status = descriptors_->ComputeDescriptors(&context, compute, &response);
    ASSERT_TRUE(status.ok()) << status.error_message();
  }
  // One call alone: one forward pass of one image.
  const std::vector<Sample> alone = ParseExposition(Scrape());
  EXPECT_EQ(Value(alone, "don_descriptor_batch_size_count"), 1);
  EXPECT_EQ(Value(alone, "don_descriptor_batch_size_sum"), 1);
  EXPECT_EQ(Value(alone, "don_descriptor_queue_depth", {{"model", job.training().model()}}), 0);

  // Eight at once: eight more images, gathered into fewer forward passes.
  std::vector<std::thread> clients;
  std::vector<grpc::Status> statuses(8);
  for (int i = 0; i < 8; ++i) {
    clients.emplace_back([&, i] {
      v1::ComputeDescriptorsResponse response;
      grpc::ClientContext context;
      statuses[i] = descriptors_->ComputeDescriptors(&context, compute, &response);
    });
  }
  for (std::thread& client : clients) client.join();
  for (const grpc::Status& status : statuses) EXPECT_TRUE(status.ok()) << status.error_message();

  const std::string text = Scrape();
  const std::vector<Sample> samples = ParseExposition(text);
  const std::map<std::string, std::string> this_job = {{"job", job.name()}};
  EXPECT_EQ(Value(samples, "don_training_step", this_job), 3);
  EXPECT_GT(Value(samples, "don_training_steps_per_second", this_job), 0);
  const double loss = Value(samples, "don_training_loss", this_job);
  EXPECT_TRUE(std::isfinite(loss) && loss >= 0) << loss;
  EXPECT_EQ(Value(samples, "don_jobs", {{"type", "train_model"}, {"state", "SUCCEEDED"}}), 1);
  EXPECT_EQ(Value(samples, "don_model_cache_resident_models"), 1);
  EXPECT_EQ(Value(samples, "don_model_cache_loads_total"), 1);
  EXPECT_GT(Value(samples, "don_model_cache_resident_bytes", {{"model", job.training().model()}}),
            1000);
  EXPECT_EQ(Value(samples, "don_rpc_requests_total",
                  {{"method", "/don.v1.DescriptorService/ComputeDescriptors"}, {"code", "OK"}}),
            9);
  EXPECT_EQ(Value(samples, "don_descriptor_batch_size_sum"), 9);
  const double batches = Value(samples, "don_descriptor_batch_size_count");
  EXPECT_GE(batches, 2);
  EXPECT_LT(batches, 9) << "the eight concurrent calls were not batched";
  EXPECT_EQ(Value(samples, "don_descriptor_batch_size_bucket", {{"le", "+Inf"}}), batches);
  EXPECT_EQ(Value(samples, "don_rpc_requests_total",
                  {{"method", "/don.v1.TrainingService/SubmitTraining"}, {"code", "OK"}}),
            1);

  const std::string check = PromtoolCheck(text, data_dir_);
  if (check == "skip") GTEST_SKIP() << "promtool not installed (Debian package prometheus)";
  EXPECT_EQ(check, "") << text;
}

TEST_F(MetricsTest, EmptyAddressServesNoMetricsAndABadOneIsAnInvalidArgument) {
  ServerOptions options;
  options.address = "127.0.0.1:0";
  options.data_dir = data_dir_;
  options.camera_scale = 0.25;
  options.metrics_address = "";
  auto server = DonServer::Start(options);
  ASSERT_TRUE(server.ok()) << server.status();
  EXPECT_EQ((*server)->metrics_port(), 0);
  (*server)->Shutdown(milliseconds(0));
  server->reset();

  for (const char* bad : {"127.0.0.1:99999", "127.0.0.1", "127.0.0.1:-1", "127.0.0.1:8o"}) {
    options.metrics_address = bad;
    const auto refused = DonServer::Start(options);
    EXPECT_EQ(refused.status().code(), absl::StatusCode::kInvalidArgument) << bad;
  }
}

TEST_F(MetricsTest, TheExecutableWritesItsMetricsPortFile) {
  const fs::path metrics_port_file = data_dir_.string() + ".metrics_port";
  fs::remove(metrics_port_file);
  fs::create_directories(data_dir_.parent_path());
  testing::ServerProcess process(data_dir_, data_dir_.string() + ".log",
                                 {"--metrics_port_file=" + metrics_port_file.string()});
  ASSERT_GT(process.port(), 0) << "exit status " << process.exit_status();
  int metrics_port = 0;
  std::ifstream(metrics_port_file) >> metrics_port;
  ASSERT_GT(metrics_port, 0);
  const std::string response = HttpGet(metrics_port, "/metrics");
  EXPECT_EQ(response.rfind("HTTP/1.1 200 OK\r\n", 0), 0u) << response.substr(0, 200);
  EXPECT_NE(Body(response).find("# TYPE don_jobs gauge"), std::string::npos);
  fs::remove(metrics_port_file);
  fs::remove(data_dir_.string() + ".log");
}

}  // namespace
}  // namespace don::server
