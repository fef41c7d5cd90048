// Security (server/auth.h): the bearer token on mutating and robot calls, TLS, and names that
// try to leave the data directory. Real servers on loopback ports: in this process through
// DonServer::Start, and the don_server executable for its flags.

#include "server/auth.h"

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <string>
#include <thread>

#include "gmock/gmock.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "proto/don/v1/descriptors.grpc.pb.h"
#include "proto/don/v1/grasping.grpc.pb.h"
#include "proto/don/v1/jobs.grpc.pb.h"
#include "proto/don/v1/models.grpc.pb.h"
#include "proto/don/v1/robot.grpc.pb.h"
#include "proto/don/v1/scenes.grpc.pb.h"
#include "proto/don/v1/training.grpc.pb.h"
#include "server/log.h"
#include "server/server.h"
#ifdef DON_HAVE_HEALTH_PROTO
#include "grpc/health/v1/health.grpc.pb.h"
#endif

namespace don::server {
namespace {
namespace fs = std::filesystem;
using ::testing::HasSubstr;
using std::chrono::milliseconds;

constexpr char kToken[] = "s3cret-token-0123456789abcdef";

std::string ReadText(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

void WriteText(const fs::path& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary);
  out << text;
}

// --- The check itself --------------------------------------------------------------------

TEST(AuthTest, ReadOnlyMethodsAreOpenAndEverythingElseNeedsTheToken) {
  for (const char* open :
       {"/grpc.health.v1.Health/Check", "/grpc.health.v1.Health/Watch",
        "/grpc.reflection.v1alpha.ServerReflection/ServerReflectionInfo",
        "/don.v1.SceneService/ListScenes", "/don.v1.SceneService/GetScene",
        "/don.v1.JobService/GetJob", "/don.v1.JobService/WatchJob",
        "/don.v1.TrainingService/ListTrainings", "/don.v1.ModelService/GetModel",
        "/don.v1.TrainingService/ListTrainingPresets", "/don.v1.SceneService/ListSceneFrames",
        "/don.v1.GraspingService/ListReferences", "/don.v1.DescriptorService/ComputeDescriptors",
        "/don.v1.DescriptorService/FindBestMatch"}) {
    EXPECT_TRUE(IsOpenMethod(open)) << open;
  }
  for (const char* closed :
       {"/don.v1.RobotService/GetStatus", "/don.v1.RobotService/EStop",
        "/don.v1.RobotService/Capture", "/don.v1.SceneService/CollectScenes",
        "/don.v1.SceneService/ImportScene", "/don.v1.SceneService/DeleteScene",
        "/don.v1.SceneService/ProcessScene", "/don.v1.JobService/CancelJob",
        "/don.v1.TrainingService/SubmitTraining", "/don.v1.TrainingService/CancelTraining",
        "/don.v1.ModelService/DeleteModel", "/don.v1.GraspingService/SetReference",
        "/don.v1.GraspingService/DeleteReference", "/don.v1.GraspingService/GraspPoint",
        "/don.v1.SomeFutureService/Anything", "", "/don.v1.SceneService/ListScenesX"}) {
    EXPECT_FALSE(IsOpenMethod(closed)) << closed;
  }
}

TEST(AuthTest, CheckAuthorizationNamesWhatIsWrong) {
  const std::string method = "/don.v1.SceneService/DeleteScene";
  EXPECT_TRUE(CheckAuthorization(method, false, "", "").ok());  // no token configured
  EXPECT_TRUE(CheckAuthorization("/don.v1.SceneService/ListScenes", false, "", kToken).ok());
  absl::Status status = CheckAuthorization(method, false, "", kToken);
  EXPECT_EQ(status.code(), absl::StatusCode::kUnauthenticated);
  EXPECT_THAT(std::string(status.message()), HasSubstr("header is missing"));
  EXPECT_THAT(std::string(status.message()), HasSubstr(method));
  status = CheckAuthorization(method, true, std::string("Basic ") + kToken, kToken);
  EXPECT_EQ(status.code(), absl::StatusCode::kUnauthenticated);
  EXPECT_THAT(std::string(status.message()), HasSubstr("does not start with \"Bearer \""));
  status = CheckAuthorization(method, true, "Bearer wrong", kToken);
  EXPECT_EQ(status.code(), absl::StatusCode::kUnauthenticated);
  EXPECT_THAT(std::string(status.message()), HasSubstr("wrong token"));
  EXPECT_FALSE(CheckAuthorization(method, true, std::string("Bearer ") + kToken + "x", kToken).ok());
  EXPECT_TRUE(CheckAuthorization(method, true, std::string("Bearer ") + kToken, kToken).ok());
}

TEST(AuthTest, ConstantTimeEqualsComparesWholeStrings) {
  EXPECT_TRUE(ConstantTimeEquals("", ""));
  EXPECT_TRUE(ConstantTimeEquals("abc", "abc"));
  EXPECT_FALSE(ConstantTimeEquals("abc", "abd"));
  EXPECT_FALSE(ConstantTimeEquals("abc", "ab"));
  EXPECT_FALSE(ConstantTimeEquals("ab", "abc"));
  EXPECT_FALSE(ConstantTimeEquals("", "a"));
  EXPECT_FALSE(ConstantTimeEquals(std::string("a\0b", 3), std::string("a\0c", 3)));
}

TEST(AuthTest, TokenFilesAreTrimmedAndChecked) {
  const fs::path dir = fs::temp_directory_path() / ("don_auth_" + std::to_string(getpid()));
  fs::create_directories(dir);
  WriteText(dir / "good", std::string("  ") + kToken + "\n");
  absl::StatusOr<std::string> token = ReadTokenFile((dir / "good").string());
  ASSERT_TRUE(token.ok()) << token.status();
  EXPECT_EQ(*token, kToken);
  WriteText(dir / "short", "abc\n");
  EXPECT_THAT(std::string(ReadTokenFile((dir / "short").string()).status().message()),
              HasSubstr("at least 16"));
  WriteText(dir / "space", "0123456789 abcdefgh");
  EXPECT_EQ(ReadTokenFile((dir / "space").string()).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(ReadTokenFile((dir / "none").string()).status().message()),
              HasSubstr("cannot be read"));
  fs::remove_all(dir);
}

TEST(AuthTest, TlsNeedsBothPemFiles) {
  SecurityOptions options;
  options.tls_cert_file = "/nonexistent/cert.pem";
  EXPECT_THAT(std::string(MakeServerCredentials(options).status().message()),
              HasSubstr("both --tls_cert_file and --tls_key_file"));
  options.tls_key_file = "/nonexistent/key.pem";
  EXPECT_THAT(std::string(MakeServerCredentials(options).status().message()),
              HasSubstr("cannot be read"));
  options = {};
  options.token = "short";
  EXPECT_EQ(MakeServerCredentials(options).status().code(), absl::StatusCode::kInvalidArgument);
}

// --- A real server with a token ----------------------------------------------------------

class SecureServerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    SetLoggingEnabled(false);
    root_ = fs::temp_directory_path() /
            ("don_secure_" + std::to_string(getpid()) + "_" +
             ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(root_);
    fs::create_directories(root_);
  }
  void TearDown() override {
    if (server_) server_->Shutdown(milliseconds(100));
    server_.reset();
    fs::remove_all(root_);
  }

  void Start(const SecurityOptions& security) {
    ServerOptions options;
    options.address = "127.0.0.1:0";
    options.data_dir = root_ / "data";
    options.camera_scale = 0.25;
    options.security = security;
    auto server = DonServer::Start(options);
    ASSERT_TRUE(server.ok()) << server.status();
    server_ = std::move(*server);
  }
  std::shared_ptr<grpc::Channel> Plaintext() const {
    return grpc::CreateChannel("127.0.0.1:" + std::to_string(server_->port()),
                               grpc::InsecureChannelCredentials());
  }
  // Runs `call` with a fresh context carrying `authorization` (none when empty).
  static grpc::Status Call(const std::string& authorization,
                           const std::function<grpc::Status(grpc::ClientContext*)>& call) {
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
    if (!authorization.empty()) context.AddMetadata("authorization", authorization);
    return call(&context);
  }

  fs::path root_;
  std::unique_ptr<DonServer> server_;
};

TEST_F(SecureServerTest, MutatingAndRobotCallsNeedTheTokenAndReadOnlyCallsDoNot) {
  SecurityOptions security;
  security.token = kToken;
  ASSERT_NO_FATAL_FAILURE(Start(security));
  auto robot = v1::RobotService::NewStub(Plaintext());
  auto scenes = v1::SceneService::NewStub(Plaintext());
  auto jobs = v1::JobService::NewStub(Plaintext());
  const std::string right = std::string("Bearer ") + kToken;

  v1::CollectScenesRequest collect;
  collect.add_objects("mug");
  collect.set_scan_duration_s(0.5);
  v1::Job job;
  auto collect_call = [&](grpc::ClientContext* c) {
    return scenes->CollectScenes(c, collect, &job);
  };
  v1::RobotStatus robot_status;
  auto estop_call = [&](grpc::ClientContext* c) {
    return robot->EStop(c, v1::EStopRequest(), &robot_status);
  };
  auto status_call = [&](grpc::ClientContext* c) {
    return robot->GetStatus(c, v1::GetRobotStatusRequest(), &robot_status);
  };

  // Missing token: a mutating call, a robot call, a read-only robot call.
  for (const auto& call : {std::function<grpc::Status(grpc::ClientContext*)>(collect_call),
                           std::function<grpc::Status(grpc::ClientContext*)>(estop_call),
                           std::function<grpc::Status(grpc::ClientContext*)>(status_call)}) {
    const grpc::Status status = Call("", call);
    EXPECT_EQ(status.error_code(), grpc::StatusCode::UNAUTHENTICATED) << status.error_message();
    EXPECT_THAT(status.error_message(), HasSubstr("\"authorization: Bearer <token>\""));
    EXPECT_THAT(status.error_message(), HasSubstr("missing"));
  }
  // Wrong token, wrong scheme.
  grpc::Status status = Call("Bearer not-the-token-at-all-0000", collect_call);
  EXPECT_EQ(status.error_code(), grpc::StatusCode::UNAUTHENTICATED);
  EXPECT_THAT(status.error_message(), HasSubstr("wrong token"));
  status = Call("Bearer not-the-token-at-all-0000", estop_call);
  EXPECT_EQ(status.error_code(), grpc::StatusCode::UNAUTHENTICATED);
  status = Call(std::string("Token ") + kToken, collect_call);
  EXPECT_EQ(status.error_code(), grpc::StatusCode::UNAUTHENTICATED);
  EXPECT_THAT(status.error_message(), HasSubstr("Bearer "));

  // The rejected calls did nothing: no job, the robot is not e-stopped.
  v1::ListJobsResponse listed;
  status = Call("", [&](auto* c) { return jobs->ListJobs(c, {}, &listed); });
  ASSERT_TRUE(status.ok()) << status.error_message();  // read-only: open
  EXPECT_EQ(listed.jobs_size(), 0);
  ASSERT_TRUE(Call(right, status_call).ok());
  EXPECT_FALSE(robot_status.estopped()) << robot_status.DebugString();

  // A rejected client stream (ImportScene) stores nothing either.
  {
    grpc::ClientContext context;
    v1::Scene scene;
    auto writer = scenes->ImportScene(&context, &scene);
    v1::ImportSceneRequest header;
    header.mutable_header()->mutable_camera()->set_width(16);
    writer->Write(header);
    writer->WritesDone();
    EXPECT_EQ(writer->Finish().error_code(), grpc::StatusCode::UNAUTHENTICATED);
  }

  // The right token: the calls go through.
  status = Call(right, collect_call);
  ASSERT_TRUE(status.ok()) << status.error_message();
  status = Call(right, estop_call);
  ASSERT_TRUE(status.ok()) << status.error_message();
  EXPECT_TRUE(robot_status.estopped());
  v1::ListScenesResponse scene_list;
  EXPECT_TRUE(Call("", [&](auto* c) { return scenes->ListScenes(c, {}, &scene_list); }).ok());
  v1::GetJobRequest get;
  get.set_name(job.name());
  v1::Job got;
  EXPECT_TRUE(Call("", [&](auto* c) { return jobs->GetJob(c, get, &got); }).ok());
  // A wrong token on an open call does not matter.
  EXPECT_TRUE(Call("Bearer nonsense", [&](auto* c) { return jobs->GetJob(c, get, &got); }).ok());
#ifdef DON_HAVE_HEALTH_PROTO
  auto health = grpc::health::v1::Health::NewStub(Plaintext());
  grpc::health::v1::HealthCheckRequest check;
  check.set_service("don.v1.RobotService");
  grpc::health::v1::HealthCheckResponse healthy;
  EXPECT_TRUE(Call("", [&](auto* c) { return health->Check(c, check, &healthy); }).ok());
  EXPECT_EQ(healthy.status(), grpc::health::v1::HealthCheckResponse::SERVING);
#endif
}

TEST_F(SecureServerTest, WithoutATokenEveryCallIsOpen) {
  ASSERT_NO_FATAL_FAILURE(Start(SecurityOptions()));
  auto robot = v1::RobotService::NewStub(Plaintext());
  v1::RobotStatus status;
  EXPECT_TRUE(Call("", [&](auto* c) { return robot->EStop(c, {}, &status); }).ok());
  EXPECT_TRUE(Call("", [&](auto* c) { return robot->Reset(c, {}, &status); }).ok());
}

// Writes a self-signed certificate for 127.0.0.1 / localhost with the openssl CLI (Debian
// package `openssl`, in scripts/packages.txt). False if openssl is missing or fails.
bool MakeSelfSignedCertificate(const fs::path& dir) {
  const std::string command =
      "openssl req -x509 -newkey rsa:2048 -nodes -days 2 -subj /CN=localhost "
      "-addext subjectAltName=DNS:localhost,IP:127.0.0.1 -keyout " +
      (dir / "key.pem").string() + " -out " + (dir / "cert.pem").string() + " >" +
      (dir / "openssl.log").string() + " 2>&1";
  return std::system(command.c_str()) == 0 && fs::exists(dir / "cert.pem");
}

TEST_F(SecureServerTest, TlsWithATokenServesSslClientsOnly) {
  ASSERT_TRUE(MakeSelfSignedCertificate(root_)) << ReadText(root_ / "openssl.log");
  SecurityOptions security;
  security.tls_cert_file = (root_ / "cert.pem").string();
  security.tls_key_file = (root_ / "key.pem").string();
  security.token = kToken;
  ASSERT_NO_FATAL_FAILURE(Start(security));
  grpc::SslCredentialsOptions ssl;
  ssl.pem_root_certs = ReadText(root_ / "cert.pem");
  const std::string address = "127.0.0.1:" + std::to_string(server_->port());
  auto tls_channel = grpc::CreateChannel(address, grpc::SslCredentials(ssl));
  auto robot = v1::RobotService::NewStub(tls_channel);
  auto scenes = v1::SceneService::NewStub(tls_channel);
  v1::RobotStatus robot_status;
  grpc::Status status =
      Call(std::string("Bearer ") + kToken, [&](auto* c) { return robot->GetStatus(c, {}, &robot_status); });
  ASSERT_TRUE(status.ok()) << status.error_message();
  EXPECT_GT(robot_status.camera().width(), 0);
  status = Call("", [&](auto* c) { return robot->GetStatus(c, {}, &robot_status); });
  EXPECT_EQ(status.error_code(), grpc::StatusCode::UNAUTHENTICATED);
  v1::ListScenesResponse listed;
  EXPECT_TRUE(Call("", [&](auto* c) { return scenes->ListScenes(c, {}, &listed); }).ok());

  // A plaintext client cannot talk to the TLS port; nor can a client that does not trust it.
  auto plain = v1::SceneService::NewStub(Plaintext());
  grpc::ClientContext plain_context;
  plain_context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(5));
  EXPECT_FALSE(plain->ListScenes(&plain_context, {}, &listed).ok());
  grpc::SslCredentialsOptions untrusting;
  untrusting.pem_root_certs = "";  // the system roots, which do not hold the test's certificate
  auto stranger = v1::SceneService::NewStub(grpc::CreateChannel(
      address, grpc::SslCredentials(untrusting)));
  grpc::ClientContext stranger_context;
  stranger_context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(5));
  EXPECT_FALSE(stranger->ListScenes(&stranger_context, {}, &listed).ok());
}

// --- Names that try to leave the data directory ------------------------------------------

TEST_F(SecureServerTest, NoNameInARequestReachesOutsideTheDataDirectory) {
  ASSERT_NO_FATAL_FAILURE(Start(SecurityOptions()));
  // A sibling of the data directory that traversal would reach.
  const fs::path victim = root_ / "victim";
  fs::create_directories(victim / "frames");
  WriteText(victim / "model.pt", "not a model");
  WriteText(victim / "keep.txt", "keep");
  auto channel = Plaintext();
  auto scenes = v1::SceneService::NewStub(channel);
  auto jobs = v1::JobService::NewStub(channel);
  auto training = v1::TrainingService::NewStub(channel);
  auto models = v1::ModelService::NewStub(channel);
  auto descriptors = v1::DescriptorService::NewStub(channel);
  auto grasping = v1::GraspingService::NewStub(channel);

  const std::vector<std::string> ids = {
      "..", "../victim", "../../victim", "%2e%2e", "a/../../victim", "/etc", "victim/..", ".",
      "..\\victim", std::string("ok\0/../victim", 13)};
  int calls = 0;
  for (const std::string& id : ids) {
    std::vector<std::pair<std::string, grpc::Status>> results;
    auto run = [&](const std::string& what,
                   const std::function<grpc::Status(grpc::ClientContext*)>& call) {
      results.emplace_back(what, Call("", call));
      ++calls;
    };
    v1::GetSceneRequest get_scene;
    get_scene.set_name("scenes/" + id);
    v1::Scene scene;
    run("GetScene", [&](auto* c) { return scenes->GetScene(c, get_scene, &scene); });
    v1::DeleteSceneRequest delete_scene;
    delete_scene.set_name("scenes/" + id);
    v1::DeleteSceneResponse deleted_scene;
    run("DeleteScene",
        [&](auto* c) { return scenes->DeleteScene(c, delete_scene, &deleted_scene); });
    v1::ProcessSceneRequest process;
    process.set_scene("scenes/" + id);
    v1::Job job;
    run("ProcessScene", [&](auto* c) { return scenes->ProcessScene(c, process, &job); });
    v1::GetJobRequest get_job;
    get_job.set_name("jobs/" + id);
    run("GetJob", [&](auto* c) { return jobs->GetJob(c, get_job, &job); });
    v1::CancelJobRequest cancel;
    cancel.set_name("jobs/" + id);
    run("CancelJob", [&](auto* c) { return jobs->CancelJob(c, cancel, &job); });
    v1::SubmitTrainingRequest submit;
    submit.add_scenes("scenes/" + id);
    submit.set_preset("cpu-default");
    run("SubmitTraining", [&](auto* c) { return training->SubmitTraining(c, submit, &job); });
    v1::GetTrainingRequest get_training;
    get_training.set_name("jobs/" + id);
    run("GetTraining", [&](auto* c) { return training->GetTraining(c, get_training, &job); });
    v1::GetModelRequest get_model;
    get_model.set_name("models/" + id);
    v1::Model model;
    run("GetModel", [&](auto* c) { return models->GetModel(c, get_model, &model); });
    v1::DeleteModelRequest delete_model;
    delete_model.set_name("models/" + id);
    v1::DeleteModelResponse deleted_model;
    run("DeleteModel",
        [&](auto* c) { return models->DeleteModel(c, delete_model, &deleted_model); });
    v1::ComputeDescriptorsRequest compute;
    compute.set_model("models/" + id);
    compute.mutable_image()->set_frame("scenes/x/frames/0");
    v1::ComputeDescriptorsResponse computed;
    run("ComputeDescriptors(model)",
        [&](auto* c) { return descriptors->ComputeDescriptors(c, compute, &computed); });
    v1::SetReferenceRequest reference;
    reference.set_model("models/" + id);
    reference.mutable_image()->set_frame("scenes/" + id + "/frames/0");
    v1::Reference made;
    run("SetReference", [&](auto* c) { return grasping->SetReference(c, reference, &made); });
    v1::GetReferenceRequest get_reference;
    get_reference.set_name("references/" + id);
    run("GetReference",
        [&](auto* c) { return grasping->GetReference(c, get_reference, &made); });
    v1::DeleteReferenceRequest delete_reference;
    delete_reference.set_name("references/" + id);
    v1::DeleteReferenceResponse deleted_reference;
    run("DeleteReference", [&](auto* c) {
      return grasping->DeleteReference(c, delete_reference, &deleted_reference);
    });
    v1::GraspPointRequest grasp;
    grasp.set_reference("references/" + id);
    v1::GraspPointResponse grasped;
    run("GraspPoint", [&](auto* c) { return grasping->GraspPoint(c, grasp, &grasped); });
    for (const auto& [what, status] : results) {
      EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT)
          << what << " with id \"" << id << "\": " << status.error_message();
    }
  }
  EXPECT_EQ(calls, 14 * static_cast<int>(ids.size()));
  EXPECT_EQ(ReadText(victim / "keep.txt"), "keep");
  EXPECT_EQ(ReadText(victim / "model.pt"), "not a model");
  EXPECT_TRUE(fs::exists(victim / "frames"));
  // Nothing was created beside the data directory either.
  std::vector<std::string> entries;
  for (const auto& entry : fs::directory_iterator(root_)) {
    entries.push_back(entry.path().filename().string());
  }
  EXPECT_THAT(entries, ::testing::UnorderedElementsAre("data", "victim"));
}

// --- The don_server executable's flags ---------------------------------------------------

// Runs don_server with `flags` until it writes its port or exits; returns the exit code
// (or -1 while it still runs, then killed).
int RunServer(const fs::path& root, const std::vector<std::string>& flags, std::string* log,
              const std::function<void(int port)>& while_running = nullptr) {
  const fs::path port_file = root / "port", log_path = root / "server.log";
  fs::remove(port_file);
  const pid_t pid = fork();
  if (pid == 0) {
    const int fd = open(log_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    dup2(fd, STDERR_FILENO);
    std::vector<std::string> args = {DON_SERVER_PATH, "--data_dir=" + (root / "data").string(),
                                     "--address=127.0.0.1:0", "--camera_scale=0.25",
                                     "--shutdown_grace_s=0", "--port_file=" + port_file.string()};
    args.insert(args.end(), flags.begin(), flags.end());
    std::vector<char*> argv;
    for (std::string& arg : args) argv.push_back(arg.data());
    argv.push_back(nullptr);
    unsetenv("DON_SERVER_TOKEN");
    execv(DON_SERVER_PATH, argv.data());
    _exit(127);
  }
  int port = 0, code = -1, status = 0;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(120);
  while (std::chrono::steady_clock::now() < deadline) {
    if (waitpid(pid, &status, WNOHANG) == pid) {
      code = WIFEXITED(status) ? WEXITSTATUS(status) : 128;
      break;
    }
    std::ifstream in(port_file);
    if (in >> port && port > 0) break;
    std::this_thread::sleep_for(milliseconds(10));
  }
  if (code == -1) {
    if (port > 0 && while_running) while_running(port);
    kill(pid, SIGTERM);
    waitpid(pid, &status, 0);
  }
  *log = ReadText(log_path);
  return code;
}

TEST_F(SecureServerTest, DonServerTakesTheTokenFromItsTokenFile) {
  WriteText(root_ / "token", std::string(kToken) + "\n");
  std::string log;
  bool checked = false;
  EXPECT_EQ(RunServer(root_, {"--token_file=" + (root_ / "token").string()}, &log,
                      [&](int port) {
                        auto robot = v1::RobotService::NewStub(grpc::CreateChannel(
                            "127.0.0.1:" + std::to_string(port),
                            grpc::InsecureChannelCredentials()));
                        v1::RobotStatus status;
                        EXPECT_EQ(Call("", [&](auto* c) { return robot->EStop(c, {}, &status); })
                                      .error_code(),
                                  grpc::StatusCode::UNAUTHENTICATED);
                        EXPECT_TRUE(Call(std::string("Bearer ") + kToken, [&](auto* c) {
                                      return robot->EStop(c, {}, &status);
                                    }).ok());
                        checked = true;
                      }),
            -1)
      << log;
  EXPECT_TRUE(checked);
  EXPECT_THAT(log, HasSubstr("token=required"));
  EXPECT_EQ(log.find(kToken), std::string::npos) << "the token must never be logged";

  // Bad security flags: exit 2 with a message naming the flag.
  WriteText(root_ / "short", "tiny\n");
  EXPECT_EQ(RunServer(root_, {"--token_file=" + (root_ / "short").string()}, &log), 2);
  EXPECT_THAT(log, HasSubstr("--token_file"));
  EXPECT_THAT(log, HasSubstr("at least 16"));
  EXPECT_EQ(RunServer(root_, {"--tls_cert_file=" + (root_ / "token").string()}, &log), 2);
  EXPECT_THAT(log, HasSubstr("--tls_key_file"));
  EXPECT_EQ(RunServer(root_, {"--tls_cert_file=" + (root_ / "token").string(),
                              "--tls_key_file=" + (root_ / "token").string()},
                      &log),
            2);
  EXPECT_THAT(log, HasSubstr("holds no PEM certificate"));
}

}  // namespace
}  // namespace don::server
