// Runs the don_server executable as a separate process: health service, SIGKILL during a robot
// job and restart (the job becomes INTERRUPTED, nothing else is lost), SIGKILL during a training
// job and restart (the job resumes from its checkpoint), SIGTERM shutdown.

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <set>
#include <string>
#include <thread>
#include <tuple>
#include <utility>

#include "core/model/descriptor_model.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "proto/don/v1/descriptors.grpc.pb.h"
#include "proto/don/v1/jobs.grpc.pb.h"
#include "proto/don/v1/models.grpc.pb.h"
#include "proto/don/v1/scenes.grpc.pb.h"
#include "proto/don/v1/training.grpc.pb.h"
#include "server/log.h"
#include "tests/server/training_fixture.h"
#ifdef DON_HAVE_HEALTH_PROTO
#include "grpc/health/v1/health.grpc.pb.h"
#include "grpc/reflection/v1alpha/reflection.grpc.pb.h"
#endif

namespace {
namespace fs = std::filesystem;
using std::chrono::milliseconds;

class ServerProcess {
 public:
  ServerProcess(const fs::path& data_dir, const fs::path& log_path) {
    port_file_ = data_dir.string() + ".port";
    fs::remove(port_file_);
    pid_ = fork();
    if (pid_ == 0) {
      const int fd = open(log_path.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
      dup2(fd, STDERR_FILENO);
      const std::string data_flag = "--data_dir=" + data_dir.string();
      const std::string port_flag = "--port_file=" + port_file_;
      execl(DON_SERVER_PATH, DON_SERVER_PATH, data_flag.c_str(), "--address=127.0.0.1:0",
            "--camera_scale=0.25", port_flag.c_str(), static_cast<char*>(nullptr));
      _exit(127);
    }
    for (int i = 0; i < 1000 && port_ == 0; ++i) {
      std::ifstream in(port_file_);
      if (!(in >> port_)) port_ = 0;
      if (port_ == 0) std::this_thread::sleep_for(milliseconds(10));
    }
  }
  ~ServerProcess() {
    if (pid_ > 0) Signal(SIGKILL);
    fs::remove(port_file_);
  }
  int port() const { return port_; }
  /// Sends `signal` and returns the exit status (or -signal).
  int Signal(int signal) {
    kill(pid_, signal);
    int status = 0;
    waitpid(pid_, &status, 0);
    pid_ = -1;
    return WIFEXITED(status) ? WEXITSTATUS(status) : -WTERMSIG(status);
  }
  std::shared_ptr<grpc::Channel> Channel() const {
    return grpc::CreateChannel("127.0.0.1:" + std::to_string(port_),
                               grpc::InsecureChannelCredentials());
  }

 private:
  pid_t pid_ = -1;
  int port_ = 0;
  std::string port_file_;
};

class ServerProcessTest : public ::testing::Test {
 protected:
  void SetUp() override {
    root_ = fs::temp_directory_path() /
            ("don_server_process_" + std::to_string(getpid()) + "_" +
             ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(root_);
    fs::create_directories(root_);
  }
  void TearDown() override { fs::remove_all(root_); }
  std::string Log() const {
    std::ifstream in(root_ / "server.log");
    return std::string(std::istreambuf_iterator<char>(in), {});
  }

  fs::path root_;
};

don::v1::Job GetJob(don::v1::JobService::Stub& jobs, const std::string& name) {
  grpc::ClientContext context;
  don::v1::GetJobRequest request;
  request.set_name(name);
  don::v1::Job job;
  EXPECT_TRUE(jobs.GetJob(&context, request, &job).ok());
  return job;
}

don::v1::Job Collect(don::v1::SceneService::Stub& scenes, double duration_s) {
  grpc::ClientContext context;
  don::v1::CollectScenesRequest request;
  request.add_objects("mug");
  request.set_scan_duration_s(duration_s);
  request.set_seed(5);
  don::v1::Job job;
  EXPECT_TRUE(scenes.CollectScenes(&context, request, &job).ok());
  return job;
}

TEST_F(ServerProcessTest, KilledDuringARobotJobRestartsWithTheJobInterrupted) {
  std::string done_name, running_name, scene_name;
  {
    ServerProcess server(root_ / "data", root_ / "server.log");
    ASSERT_GT(server.port(), 0) << Log();
    auto jobs = don::v1::JobService::NewStub(server.Channel());
    auto scenes = don::v1::SceneService::NewStub(server.Channel());
    done_name = Collect(*scenes, 1.0).name();
    don::v1::Job done;
    for (int i = 0; i < 1000; ++i) {
      done = GetJob(*jobs, done_name);
      if (done.state() == don::v1::JOB_STATE_SUCCEEDED) break;
      std::this_thread::sleep_for(milliseconds(10));
    }
    ASSERT_EQ(done.state(), don::v1::JOB_STATE_SUCCEEDED) << done.DebugString();
    scene_name = done.collect_scenes().scenes(0);
    running_name = Collect(*scenes, 600.0).name();
    for (int i = 0; i < 1000; ++i) {
      const don::v1::Job job = GetJob(*jobs, running_name);
      if (job.state() == don::v1::JOB_STATE_RUNNING && job.progress().fraction() > 0) break;
      std::this_thread::sleep_for(milliseconds(10));
    }
    EXPECT_EQ(server.Signal(SIGKILL), -SIGKILL);
  }
  ServerProcess server(root_ / "data", root_ / "server.log");
  ASSERT_GT(server.port(), 0) << Log();
  auto jobs = don::v1::JobService::NewStub(server.Channel());
  auto scenes = don::v1::SceneService::NewStub(server.Channel());
  const don::v1::Job interrupted = GetJob(*jobs, running_name);
  EXPECT_EQ(interrupted.state(), don::v1::JOB_STATE_INTERRUPTED) << interrupted.DebugString();
  EXPECT_NE(interrupted.error().message().find("not resumed"), std::string::npos);
  EXPECT_EQ(GetJob(*jobs, done_name).state(), don::v1::JOB_STATE_SUCCEEDED);
  grpc::ClientContext context;
  don::v1::ListScenesResponse listed;
  ASSERT_TRUE(scenes->ListScenes(&context, {}, &listed).ok());
  ASSERT_EQ(listed.scenes_size(), 1);  // the killed scan's staging folder was discarded
  EXPECT_EQ(listed.scenes(0).name(), scene_name);
  EXPECT_EQ(
      std::distance(fs::directory_iterator(root_ / "data" / "scenes"), fs::directory_iterator()),
      1);
  EXPECT_NE(Log().find("event=job_recovered"), std::string::npos);
  EXPECT_EQ(server.Signal(SIGTERM), 0) << Log();
}

TEST_F(ServerProcessTest, KilledDuringTrainingRestartsAndTheJobResumesFromItsCheckpoint) {
  don::server::SetLoggingEnabled(false);
  const fs::path data = root_ / "data";
  const std::vector<std::string> scenes = don::server::testing::ImportProcessedScenes(data, 2);
  ASSERT_EQ(scenes.size(), 2u);
  const int kSteps = 12;
  std::string job_name;
  int killed_at_step = 0;
  {
    ServerProcess server(data, root_ / "server.log");
    ASSERT_GT(server.port(), 0) << Log();
    auto training = don::v1::TrainingService::NewStub(server.Channel());
    grpc::ClientContext context;
    don::v1::Job job;
    ASSERT_TRUE(
        training
            ->SubmitTraining(&context, don::server::testing::TinyTraining(scenes, kSteps, 2), &job)
            .ok());
    job_name = job.name();
    auto jobs = don::v1::JobService::NewStub(server.Channel());
    for (int i = 0; i < 12000; ++i) {
      job = GetJob(*jobs, job_name);
      killed_at_step = job.training().progress().step();
      if (killed_at_step >= 3 || job.state() >= don::v1::JOB_STATE_SUCCEEDED) break;
      std::this_thread::sleep_for(milliseconds(10));
    }
    ASSERT_EQ(job.state(), don::v1::JOB_STATE_RUNNING) << job.DebugString();
    ASSERT_LT(killed_at_step, kSteps);
    EXPECT_EQ(server.Signal(SIGKILL), -SIGKILL);
  }
  ServerProcess server(data, root_ / "server.log");
  ASSERT_GT(server.port(), 0) << Log();
  auto jobs = don::v1::JobService::NewStub(server.Channel());
  don::v1::Job job;
  for (int i = 0; i < 12000; ++i) {
    job = GetJob(*jobs, job_name);
    if (job.state() >= don::v1::JOB_STATE_SUCCEEDED) break;
    std::this_thread::sleep_for(milliseconds(10));
  }
  ASSERT_EQ(job.state(), don::v1::JOB_STATE_SUCCEEDED) << job.DebugString() << Log();
  EXPECT_GT(job.training().resumed_from_step(), 0);
  EXPECT_LT(job.training().resumed_from_step(), kSteps);
  EXPECT_EQ(job.training().steps(), kSteps);
  EXPECT_NE(Log().find("event=job_recovered"), std::string::npos);
  // The model is registered, loads, and serves descriptors; nothing of the training is left.
  const std::string id = job_name.substr(std::string("jobs/").size());
  EXPECT_TRUE(don::model::DescriptorModel::Load((data / "models" / id / "model.pt").string()).ok());
  EXPECT_FALSE(fs::exists(data / "models" / (".training-" + id)));
  auto models = don::v1::ModelService::NewStub(server.Channel());
  grpc::ClientContext get_context;
  don::v1::GetModelRequest get;
  get.set_name(job.training().model());
  don::v1::Model model;
  ASSERT_TRUE(models->GetModel(&get_context, get, &model).ok());
  EXPECT_EQ(model.steps(), kSteps);
  auto descriptors = don::v1::DescriptorService::NewStub(server.Channel());
  grpc::ClientContext compute_context;
  don::v1::ComputeDescriptorsRequest compute;
  compute.set_model(model.name());
  auto log = don::scene::SceneLog::Open(data / scenes[0]);
  ASSERT_TRUE(log.ok());
  compute.mutable_image()->set_frame(scenes[0] + "/frames/" +
                                     std::to_string(log->FrameIndices().front()));
  don::v1::ComputeDescriptorsResponse response;
  const grpc::Status status = descriptors->ComputeDescriptors(&compute_context, compute, &response);
  ASSERT_TRUE(status.ok()) << status.error_message();
  EXPECT_EQ(response.descriptors().data().size(), 48u * 64u * 3u * 4u);
  EXPECT_EQ(server.Signal(SIGTERM), 0) << Log();
}

#ifdef DON_HAVE_HEALTH_PROTO
TEST_F(ServerProcessTest, HealthServiceServesEveryServiceAndSigtermExitsCleanly) {
  ServerProcess server(root_ / "data", root_ / "server.log");
  ASSERT_GT(server.port(), 0) << Log();
  auto health = grpc::health::v1::Health::NewStub(server.Channel());
  for (const char* service :
       {"", "don.v1.RobotService", "don.v1.SceneService", "don.v1.JobService",
        "don.v1.TrainingService", "don.v1.ModelService", "don.v1.DescriptorService",
        "don.v1.GraspingService"}) {
    grpc::ClientContext context;
    grpc::health::v1::HealthCheckRequest request;
    request.set_service(service);
    grpc::health::v1::HealthCheckResponse response;
    const grpc::Status status = health->Check(&context, request, &response);
    ASSERT_TRUE(status.ok()) << service << ": " << status.error_message();
    EXPECT_EQ(response.status(), grpc::health::v1::HealthCheckResponse::SERVING) << service;
  }
  grpc::ClientContext context;
  grpc::health::v1::HealthCheckRequest request;
  request.set_service("no.such.Service");
  grpc::health::v1::HealthCheckResponse response;
  EXPECT_EQ(health->Check(&context, request, &response).error_code(), grpc::StatusCode::NOT_FOUND);

  // Reflection lists the API's services (gRPC 1.51 serves the v1alpha protocol).
  {
    auto reflection = grpc::reflection::v1alpha::ServerReflection::NewStub(server.Channel());
    grpc::ClientContext reflection_context;
    auto stream = reflection->ServerReflectionInfo(&reflection_context);
    grpc::reflection::v1alpha::ServerReflectionRequest list;
    list.set_list_services("");
    ASSERT_TRUE(stream->Write(list));
    grpc::reflection::v1alpha::ServerReflectionResponse listed;
    ASSERT_TRUE(stream->Read(&listed));
    stream->WritesDone();
    std::set<std::string> names;
    for (const auto& service : listed.list_services_response().service()) {
      names.insert(service.name());
    }
    for (const char* expected : {"don.v1.RobotService", "don.v1.SceneService", "don.v1.JobService",
                                 "don.v1.TrainingService", "don.v1.ModelService",
                                 "don.v1.DescriptorService", "don.v1.GraspingService",
                                 "grpc.health.v1.Health"}) {
      EXPECT_EQ(names.count(expected), 1u) << expected;
    }
    EXPECT_TRUE(stream->Finish().ok());
  }

  // A running robot job is recorded INTERRUPTED by a graceful shutdown too.
  auto jobs = don::v1::JobService::NewStub(server.Channel());
  auto scenes = don::v1::SceneService::NewStub(server.Channel());
  const std::string running = Collect(*scenes, 600.0).name();
  for (int i = 0; i < 1000; ++i) {
    if (GetJob(*jobs, running).state() == don::v1::JOB_STATE_RUNNING) break;
    std::this_thread::sleep_for(milliseconds(10));
  }
  const auto start = std::chrono::steady_clock::now();
  EXPECT_EQ(server.Signal(SIGTERM), 0) << Log();
  EXPECT_LT(std::chrono::steady_clock::now() - start, std::chrono::seconds(5));
  const std::string log = Log();
  EXPECT_NE(log.find("event=server_started"), std::string::npos) << log;
  EXPECT_NE(log.find("event=signal signal=SIGTERM"), std::string::npos) << log;
  EXPECT_NE(log.find("state=INTERRUPTED"), std::string::npos) << log;
  EXPECT_NE(log.find("event=server_stopped"), std::string::npos) << log;
}
#endif

// Runs don_server with `flags` (for flags it exits on); its stdout and stderr, and its exit
// status in `exit_status`.
std::string RunServer(const std::string& flags, int* exit_status) {
  const std::string command = std::string(DON_SERVER_PATH) + " " + flags + " 2>&1";
  FILE* pipe = popen(command.c_str(), "r");
  std::string output;
  char buffer[4096];
  while (size_t n = fread(buffer, 1, sizeof(buffer), pipe)) output.append(buffer, n);
  *exit_status = WEXITSTATUS(pclose(pipe));
  return output;
}

TEST_F(ServerProcessTest, BadFlagsExitWithUsage) {
  int exit_status = 0;
  const std::string output = RunServer("--bogus=1", &exit_status);
  EXPECT_EQ(exit_status, 2);
  EXPECT_NE(output.find("unknown flag --bogus"), std::string::npos) << output;
}

TEST_F(ServerProcessTest, BatchingFlagsOutOfRangeExitWithUsage) {
  const std::pair<std::string, std::string> cases[] = {
      {"--descriptor_max_batch=0", "descriptor_max_batch is 0; it must be in [1, 64]"},
      {"--descriptor_max_batch=eight", "must be integers"},
      {"--descriptor_batch_delay_ms=-1", "a number in [0, 1000]"},
      {"--descriptor_max_queue=0", "descriptor_max_queue is 0; it must be in [1, 100000]"}};
  for (const auto& [flag, words] : cases) {
    int exit_status = 0;
    const std::string output = RunServer("--data_dir=/nonexistent " + flag, &exit_status);
    EXPECT_EQ(exit_status, 2) << flag;
    EXPECT_NE(output.find(words), std::string::npos) << flag << ": " << output;
  }
}

// --torch_device: a malformed name is a usage error; "cuda" without a GPU build stops at start
// with the device named (a GPU build may start; that case is not checked here).
TEST_F(ServerProcessTest, TorchDeviceIsCheckedAtStart) {
  auto run = [](const std::string& flags) {
    // `timeout`: a server that does start (a GPU build) would otherwise run until stopped.
    const std::string command =
        std::string("timeout 30 ") + DON_SERVER_PATH + " " + flags + " 2>&1";
    FILE* pipe = popen(command.c_str(), "r");
    std::string output;
    char buffer[4096];
    while (size_t n = fread(buffer, 1, sizeof(buffer), pipe)) output.append(buffer, n);
    return std::make_pair(WEXITSTATUS(pclose(pipe)), output);
  };
  auto [code, output] = run("--torch_device=gpu");
  EXPECT_EQ(code, 2);
  EXPECT_NE(output.find("--torch_device: device 'gpu'"), std::string::npos) << output;
  const std::string data_dir = testing::TempDir() + "/torch_device_data";
  std::tie(code, output) =
      run("--torch_device=cuda --address=127.0.0.1:0 --data_dir=" + data_dir);
  if (output.find("torch::cuda::is_available() is false") != std::string::npos) {
    EXPECT_NE(code, 0);
    EXPECT_NE(output.find("device 'cuda'"), std::string::npos) << output;
  } else {
    GTEST_SKIP() << "this build has a GPU, the server started: " << output;
  }
}

}  // namespace
