// donctl end to end: a real don_server process on a loopback port with a temporary data
// directory, and donctl run as a subprocess for every command family, checking exit codes,
// human output and the --json output (parsed back into the API's messages).

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <string>
#include <thread>
#include <vector>

#include "core/scene/scene_log.h"
#include "gmock/gmock.h"
#include "google/protobuf/struct.pb.h"
#include "google/protobuf/util/json_util.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "opencv2/imgcodecs.hpp"
#include "proto/don/v1/descriptors.grpc.pb.h"
#include "proto/don/v1/grasping.pb.h"
#include "proto/don/v1/jobs.pb.h"
#include "proto/don/v1/models.pb.h"
#include "proto/don/v1/robot.pb.h"
#include "proto/don/v1/scenes.pb.h"
#include "server/log.h"
#include "tests/server/training_fixture.h"
#include "tests/training/test_scenes.h"

namespace {
namespace fs = std::filesystem;
using ::testing::HasSubstr;
using std::chrono::milliseconds;

std::string ReadFile(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

/// don_server on 127.0.0.1 with a free port and the simulated robot at quarter resolution.
class ServerProcess {
 public:
  ServerProcess(const fs::path& data_dir, const fs::path& log_path,
                std::vector<std::string> extra_flags = {}) {
    port_file_ = data_dir.string() + ".port";
    fs::remove(port_file_);
    pid_ = fork();
    if (pid_ == 0) {
      const int fd = open(log_path.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
      dup2(fd, STDERR_FILENO);
      const std::string data_flag = "--data_dir=" + data_dir.string();
      const std::string port_flag = "--port_file=" + port_file_;
      std::vector<std::string> args = {DON_SERVER_PATH, data_flag, "--address=127.0.0.1:0",
                                       "--camera_scale=0.25", "--shutdown_grace_s=0", port_flag};
      args.insert(args.end(), extra_flags.begin(), extra_flags.end());
      std::vector<char*> argv;
      for (std::string& arg : args) argv.push_back(arg.data());
      argv.push_back(nullptr);
      execv(DON_SERVER_PATH, argv.data());
      _exit(127);
    }
    // Normally about a second (loading LibTorch); generous for a loaded 2-core machine. Stops
    // early if the server exits.
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(180);
    while (port_ == 0 && std::chrono::steady_clock::now() < deadline) {
      std::ifstream in(port_file_);
      if (!(in >> port_)) port_ = 0;
      if (port_ != 0) break;
      if (waitpid(pid_, nullptr, WNOHANG) == pid_) {
        pid_ = -1;
        break;
      }
      std::this_thread::sleep_for(milliseconds(10));
    }
  }
  ~ServerProcess() {
    if (pid_ > 0) {
      kill(pid_, SIGKILL);
      waitpid(pid_, nullptr, 0);
    }
    fs::remove(port_file_);
  }
  int port() const { return port_; }
  std::string address() const { return "127.0.0.1:" + std::to_string(port_); }

 private:
  pid_t pid_ = -1;
  int port_ = 0;
  std::string port_file_;
};

struct Result {
  int code = -1;
  std::string out, err;
};

class DonctlTest : public ::testing::Test {
 protected:
  void SetUp() override {
    don::server::SetLoggingEnabled(false);
    root_ = fs::temp_directory_path() /
            ("donctl_" + std::to_string(getpid()) + "_" +
             ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(root_);
    fs::create_directories(root_);
  }
  void TearDown() override {
    server_.reset();
    fs::remove_all(root_);
  }

  /// Starts the server on root_/data (after anything written there).
  void StartServer(std::vector<std::string> extra_flags = {}) {
    server_ = std::make_unique<ServerProcess>(root_ / "data", root_ / "server.log",
                                              std::move(extra_flags));
    ASSERT_GT(server_->port(), 0) << ReadFile(root_ / "server.log");
  }

  /// Runs donctl with `args` (and --server pointing at the test's server), capturing both
  /// streams.
  Result Donctl(std::vector<std::string> args) {
    if (server_) args.insert(args.begin(), "--server=" + server_->address());
    const fs::path out_path = root_ / "donctl.out", err_path = root_ / "donctl.err";
    const pid_t pid = fork();
    if (pid == 0) {
      const int out = open(out_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
      const int err = open(err_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
      dup2(out, STDOUT_FILENO);
      dup2(err, STDERR_FILENO);
      unsetenv("DON_TOKEN");
      for (const auto& [name, value] : env_) setenv(name.c_str(), value.c_str(), 1);
      std::vector<char*> argv = {const_cast<char*>(DONCTL_PATH)};
      for (std::string& arg : args) argv.push_back(arg.data());
      argv.push_back(nullptr);
      execv(DONCTL_PATH, argv.data());
      _exit(127);
    }
    int status = 0;
    waitpid(pid, &status, 0);
    Result result;
    result.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    result.out = ReadFile(out_path);
    result.err = ReadFile(err_path);
    return result;
  }

  /// Parses donctl's --json stdout into `message`.
  template <typename Message>
  Message Parse(const Result& result) {
    Message message;
    const auto status = google::protobuf::util::JsonStringToMessage(result.out, &message);
    EXPECT_TRUE(status.ok()) << status.ToString() << "\n" << result.out;
    return message;
  }

  fs::path root_;
  std::unique_ptr<ServerProcess> server_;
  std::map<std::string, std::string> env_;  ///< environment variables donctl runs with
};

std::string Describe(const Result& r) {
  return "exit " + std::to_string(r.code) + "\nstdout:\n" + r.out + "\nstderr:\n" + r.err;
}

TEST_F(DonctlTest, BadFlagsExitTwoAndUnknownIdsExitThree) {
  ASSERT_NO_FATAL_FAILURE(StartServer());
  Result r = Donctl({"scenes", "list", "--bogus"});
  EXPECT_EQ(r.code, 2) << Describe(r);
  EXPECT_THAT(r.err, HasSubstr("unknown flag --bogus"));
  r = Donctl({"scenes", "collect", "--object=mug", "--scan-duration-s=soon"});
  EXPECT_EQ(r.code, 2) << Describe(r);
  EXPECT_THAT(r.err, HasSubstr("--scan-duration-s: \"soon\" is not a number"));
  // A value only the server can judge: its INVALID_ARGUMENT, and the flag that set the field.
  r = Donctl({"scenes", "collect", "--object=no-such-object", "--scan-duration-s=1"});
  EXPECT_EQ(r.code, 2) << Describe(r);
  EXPECT_THAT(r.err, HasSubstr("INVALID_ARGUMENT: objects[0]: \"no-such-object\""));
  EXPECT_THAT(r.err, HasSubstr("check --object"));

  r = Donctl({"scenes", "get", "nope"});
  EXPECT_EQ(r.code, 3) << Describe(r);
  EXPECT_THAT(r.err, HasSubstr("NOT_FOUND"));
  EXPECT_THAT(r.err, HasSubstr("donctl scenes list"));
  EXPECT_EQ(Donctl({"jobs", "get", "jobs/nope"}).code, 3);
  EXPECT_EQ(Donctl({"models", "show", "nope"}).code, 3);
  r = Donctl({"--json", "models", "delete", "nope"});
  EXPECT_EQ(r.code, 3) << Describe(r);
  google::protobuf::Struct error;
  ASSERT_TRUE(google::protobuf::util::JsonStringToMessage(r.err, &error).ok()) << r.err;
  EXPECT_EQ(error.fields().at("error").struct_value().fields().at("code").string_value(),
            "NOT_FOUND");
  EXPECT_EQ(error.fields().at("error").struct_value().fields().at("exit_code").number_value(), 3);
}

TEST_F(DonctlTest, CollectsListsGetsAndDeletesAScene) {
  ASSERT_NO_FATAL_FAILURE(StartServer());
  Result r = Donctl({"scenes", "collect", "--object=mug", "--scan-duration-s=1", "--seed=5"});
  ASSERT_EQ(r.code, 0) << Describe(r);
  EXPECT_THAT(r.err, HasSubstr("SUCCEEDED 100%"));  // the progress line's last state
  ASSERT_THAT(r.out, ::testing::StartsWith("scenes/"));
  const std::string scene = r.out.substr(0, r.out.find('\n'));

  r = Donctl({"--json", "scenes", "list"});
  ASSERT_EQ(r.code, 0) << Describe(r);
  const auto listed = Parse<don::v1::ListScenesResponse>(r);
  ASSERT_EQ(listed.scenes_size(), 1);
  EXPECT_EQ(listed.scenes(0).name(), scene);
  EXPECT_GT(listed.scenes(0).frame_count(), 0);
  EXPECT_EQ(listed.scenes(0).objects(0), "mug");

  r = Donctl({"scenes", "get", scene});
  ASSERT_EQ(r.code, 0) << Describe(r);
  EXPECT_THAT(r.out, HasSubstr("camera: 160x120"));
  EXPECT_THAT(r.out, HasSubstr("objects: mug"));

  // Processing: fusion, masks and rendered depth, as a job in the processing lane.
  r = Donctl({"scenes", "process", scene});
  ASSERT_EQ(r.code, 0) << Describe(r);
  EXPECT_THAT(r.out, HasSubstr(scene + ": "));
  EXPECT_THAT(r.out, HasSubstr(" objects"));
  r = Donctl({"scenes", "get", scene});
  EXPECT_THAT(r.out, HasSubstr("masks: yes"));
  EXPECT_EQ(Donctl({"scenes", "process", "scenes/nope"}).code, 3);

  r = Donctl({"--json", "jobs", "list", "--state=succeeded"});
  ASSERT_EQ(r.code, 0) << Describe(r);
  const auto jobs = Parse<don::v1::ListJobsResponse>(r);
  ASSERT_EQ(jobs.jobs_size(), 2);  // the collection and the processing
  int collect = -1;
  for (int i = 0; i < jobs.jobs_size(); ++i) {
    if (jobs.jobs(i).type() == don::v1::JOB_TYPE_COLLECT_SCENES) collect = i;
  }
  ASSERT_GE(collect, 0);
  EXPECT_EQ(jobs.jobs(collect).collect_scenes().scenes(0), scene);
  r = Donctl({"jobs", "get", jobs.jobs(collect).name()});
  EXPECT_EQ(r.code, 0) << Describe(r);
  EXPECT_THAT(r.out, HasSubstr("COLLECT_SCENES  SUCCEEDED"));
  EXPECT_EQ(Donctl({"jobs", "list", "--state=sleeping"}).code, 2);

  r = Donctl({"scenes", "delete", scene});
  EXPECT_EQ(r.code, 0) << Describe(r);
  EXPECT_EQ(Donctl({"scenes", "get", scene}).code, 3);
}

TEST_F(DonctlTest, TrainsThenComputesDescriptorsAndMatches) {
  const std::vector<std::string> scenes =
      don::server::testing::ImportProcessedScenes(root_ / "data", 2);
  ASSERT_EQ(scenes.size(), 2u);
  auto log = don::scene::SceneLog::Open(root_ / "data" / "scenes" / "box1");
  ASSERT_TRUE(log.ok()) << log.status();
  const std::string frame_a = scenes[0] + "/frames/0";
  const std::string frame_b = scenes[1] + "/frames/" + std::to_string(log->FrameIndices().back());
  ASSERT_NO_FATAL_FAILURE(StartServer());

  const std::vector<std::string> tiny = {
      "--image-width=64",    "--descriptor-dim=3",     "--backbone=resnet18",
      "--pairs-per-step=1",  "--matches-per-pair=200", "--checkpoint-every=2",
      "--min-pair-distance-m=0.05", "--seed=3"};
  std::vector<std::string> train = {"train", "--scene", scenes[0], "--scene=box1", "--steps=4"};
  train.insert(train.end(), tiny.begin(), tiny.end());
  Result r = Donctl(train);
  ASSERT_EQ(r.code, 0) << Describe(r);
  EXPECT_THAT(r.err, HasSubstr("step 4/4  loss "));  // the live progress line
  EXPECT_THAT(r.err, HasSubstr("hard-neg"));
  EXPECT_THAT(r.err, HasSubstr("ETA"));
  ASSERT_THAT(r.out, ::testing::StartsWith("models/"));
  EXPECT_THAT(r.out, HasSubstr("4 steps, final loss"));
  const std::string model = r.out.substr(0, r.out.find(' '));

  r = Donctl({"--json", "models", "list"});
  ASSERT_EQ(r.code, 0) << Describe(r);
  const auto models = Parse<don::v1::ListModelsResponse>(r);
  ASSERT_EQ(models.models_size(), 1);
  EXPECT_EQ(models.models(0).name(), model);
  EXPECT_EQ(models.models(0).descriptor_dim(), 3);
  EXPECT_EQ(models.models(0).steps(), 4);
  r = Donctl({"models", "show", model});
  ASSERT_EQ(r.code, 0) << Describe(r);
  EXPECT_THAT(r.out, HasSubstr("network: resnet18, D = 3"));
  EXPECT_THAT(r.out, HasSubstr("trained at 64x48"));
  EXPECT_THAT(r.out, HasSubstr("match threshold: "));

  // Descriptors: the PNG and .npy match what the server computes for the same frame.
  const fs::path prefix = root_ / "out" / "box0_f0";
  r = Donctl({"--json", "descriptors", "compute", "--model", model, "--frame", frame_a,
              "--out", prefix.string()});
  ASSERT_EQ(r.code, 0) << Describe(r);
  const auto summary = Parse<google::protobuf::Struct>(r);
  EXPECT_EQ(summary.fields().at("npy").string_value(), prefix.string() + ".npy");
  const cv::Mat png = cv::imread(prefix.string() + ".png", cv::IMREAD_UNCHANGED);
  ASSERT_FALSE(png.empty());
  EXPECT_EQ(png.cols, 64);
  EXPECT_EQ(png.rows, 48);
  EXPECT_EQ(png.channels(), 3);
  cv::Scalar mean, spread;
  cv::meanStdDev(png, mean, spread);
  EXPECT_GT(spread[0] + spread[1] + spread[2], 10.0) << "the picture is flat";
  const std::string npy = ReadFile(prefix.string() + ".npy");
  ASSERT_GT(npy.size(), 128u);
  EXPECT_EQ(npy.substr(1, 5), "NUMPY");
  EXPECT_THAT(npy.substr(0, 128), HasSubstr("'shape': (48, 64, 3)"));
  {
    grpc::ChannelArguments arguments;
    arguments.SetMaxReceiveMessageSize(64 << 20);
    auto stub = don::v1::DescriptorService::NewStub(grpc::CreateCustomChannel(
        server_->address(), grpc::InsecureChannelCredentials(), arguments));
    grpc::ClientContext context;
    don::v1::ComputeDescriptorsRequest request;
    request.set_model(model);
    request.mutable_image()->set_frame(frame_a);
    don::v1::ComputeDescriptorsResponse response;
    ASSERT_TRUE(stub->ComputeDescriptors(&context, request, &response).ok());
    const std::string& expected = response.descriptors().data();
    ASSERT_EQ(npy.size() % 64, expected.size() % 64);
    EXPECT_TRUE(npy.substr(npy.size() - expected.size()) == expected) << "npy data differs";
  }
  r = Donctl({"descriptors", "compute", "--model", model, "--frame", frame_a, "--image=x.png"});
  EXPECT_EQ(r.code, 2) << Describe(r);
  EXPECT_THAT(r.err, HasSubstr("exactly one of --frame"));

  // Match: a pixel's best match in its own image is itself at distance 0.
  r = Donctl({"--json", "match", "--model", model, "--frame", frame_a, "--u=40", "--v=20",
              "--target-frame", frame_a, "--target-frame", frame_b});
  ASSERT_EQ(r.code, 0) << Describe(r);
  const auto match = Parse<google::protobuf::Struct>(r);
  const auto& matches = match.fields().at("matches").list_value();
  ASSERT_EQ(matches.values_size(), 2);
  const auto& self = matches.values(0).struct_value().fields();
  EXPECT_EQ(self.at("target").string_value(), frame_a);
  EXPECT_EQ(self.at("u").number_value(), 40);
  EXPECT_EQ(self.at("v").number_value(), 20);
  EXPECT_EQ(self.at("distance").number_value(), 0);
  const auto& other = matches.values(1).struct_value().fields();
  EXPECT_EQ(other.at("target").string_value(), frame_b);
  EXPECT_GE(other.at("distance").number_value(), 0);
  EXPECT_EQ(match.fields().at("reference").struct_value().fields().at("descriptor")
                .list_value().values_size(), 3);
  r = Donctl({"match", "--model", model, "--frame", frame_a, "--u=40", "--v=20",
              "--target-frame", frame_b, "--threshold=1000"});
  ASSERT_EQ(r.code, 0) << Describe(r);
  EXPECT_THAT(r.out, HasSubstr(frame_b));
  EXPECT_THAT(r.out, HasSubstr("yes"));  // accepted under a huge threshold
  r = Donctl({"match", "--model", model, "--frame", frame_a, "--u=400", "--v=20",
              "--target-frame", frame_b});
  EXPECT_EQ(r.code, 2) << Describe(r);
  EXPECT_THAT(r.err, HasSubstr("outside the 64x48 reference image"));
  r = Donctl({"match", "--model", model, "--frame", scenes[0] + "/frames/100000", "--u=1",
              "--v=1", "--target-frame", frame_b});
  EXPECT_EQ(r.code, 3) << Describe(r);

  // A long training detached: its model is not ready (exit 4) until it ends; cancel it and
  // watch it end CANCELLED (exit 1).
  train = {"--json", "train", "--scene=box0", "--steps=100000", "--detach"};
  train.insert(train.end(), tiny.begin(), tiny.end());
  r = Donctl(train);
  ASSERT_EQ(r.code, 0) << Describe(r);
  const auto job = Parse<don::v1::Job>(r);
  ASSERT_THAT(job.name(), ::testing::StartsWith("jobs/"));
  const std::string pending_model = "models/" + job.name().substr(5);
  r = Donctl({"models", "show", pending_model});
  EXPECT_EQ(r.code, 4) << Describe(r);
  EXPECT_THAT(r.err, HasSubstr("not ready"));
  EXPECT_THAT(r.err, HasSubstr("donctl jobs watch"));
  r = Donctl({"descriptors", "compute", "--model", pending_model, "--frame", frame_a,
              "--out", (root_ / "pending").string()});
  EXPECT_EQ(r.code, 4) << Describe(r);
  r = Donctl({"jobs", "cancel", job.name()});
  EXPECT_EQ(r.code, 0) << Describe(r);
  r = Donctl({"jobs", "watch", job.name()});
  EXPECT_EQ(r.code, 1) << Describe(r);
  EXPECT_THAT(r.out, HasSubstr("CANCELLED"));
}

TEST_F(DonctlTest, TrainsIntoAModelNameLabelsAVersionAndShowsIt) {
  const std::vector<std::string> scenes =
      don::server::testing::ImportProcessedScenes(root_ / "data", 2);
  ASSERT_EQ(scenes.size(), 2u);
  ASSERT_NO_FATAL_FAILURE(StartServer());
  std::vector<std::string> train = {"train",
                                    "--scene", scenes[0], "--scene", scenes[1],
                                    "--steps=2", "--image-width=64", "--descriptor-dim=3",
                                    "--backbone=resnet18", "--pairs-per-step=1",
                                    "--matches-per-pair=200", "--checkpoint-every=2",
                                    "--min-pair-distance-m=0.05", "--seed=3"};
  std::vector<std::string> bad = train;
  bad.push_back("--model-name=Mug");
  Result r = Donctl(bad);
  EXPECT_EQ(r.code, 2) << Describe(r);
  EXPECT_THAT(r.err, HasSubstr("--model-name"));
  bad = train;
  bad.push_back("--world-size=-1");
  r = Donctl(bad);
  EXPECT_EQ(r.code, 2) << Describe(r);
  EXPECT_THAT(r.err, HasSubstr("--world-size"));
  // Data-parallel training needs servers on a shared PostgreSQL queue; this one has SQLite.
  bad = train;
  bad.push_back("--world-size=2");
  r = Donctl(bad);
  EXPECT_EQ(r.code, 4) << Describe(r);
  EXPECT_THAT(r.err, HasSubstr("PostgreSQL"));
  train.push_back("--model-name=mug");
  r = Donctl(train);
  ASSERT_EQ(r.code, 0) << Describe(r);
  EXPECT_THAT(r.out, HasSubstr("(models/mug/versions/1)"));
  const std::string model = r.out.substr(0, r.out.find(' '));

  r = Donctl({"models", "label", "mug", "stable", "1"});
  ASSERT_EQ(r.code, 0) << Describe(r);
  EXPECT_THAT(r.out, HasSubstr("models/mug@stable -> models/mug/versions/1 (" + model + ")"));
  r = Donctl({"models", "show", "mug@stable"});
  ASSERT_EQ(r.code, 0) << Describe(r);
  EXPECT_THAT(r.out, HasSubstr(model));
  EXPECT_THAT(r.out, HasSubstr("version: models/mug/versions/1, labels: stable"));
  EXPECT_THAT(r.out, HasSubstr("ready: yes"));
  r = Donctl({"models", "list", "--model-name=mug"});
  ASSERT_EQ(r.code, 0) << Describe(r);
  EXPECT_THAT(r.out, HasSubstr("MODEL NAME"));
  EXPECT_THAT(r.out, ::testing::ContainsRegex("mug +1 +stable +yes"));
  r = Donctl({"models", "label", "mug", "stable", "2"});
  EXPECT_EQ(r.code, 3) << Describe(r);
  EXPECT_THAT(r.err, HasSubstr("no version 2"));
  EXPECT_EQ(Donctl({"models", "label", "mug", "stable", "two"}).code, 2);
  EXPECT_EQ(Donctl({"models", "label", "mug", "stable"}).code, 2);
  r = Donctl({"models", "unlabel", "mug", "stable"});
  EXPECT_EQ(r.code, 0) << Describe(r);
  EXPECT_EQ(Donctl({"models", "show", "models/mug@stable"}).code, 3);
  r = Donctl({"models", "show", "mug/versions/1"});
  EXPECT_EQ(r.code, 0) << Describe(r);
  EXPECT_THAT(r.out, HasSubstr("labels: none"));
}

TEST_F(DonctlTest, RobotStatusEStopCaptureAndReset) {
  ASSERT_NO_FATAL_FAILURE(StartServer());
  Result r = Donctl({"--json", "robot", "status"});
  ASSERT_EQ(r.code, 0) << Describe(r);
  auto status = Parse<don::v1::RobotStatus>(r);
  EXPECT_EQ(status.backend(), "sim");
  EXPECT_FALSE(status.estopped());
  EXPECT_EQ(status.camera().width(), 160);

  r = Donctl({"robot", "estop"});
  ASSERT_EQ(r.code, 0) << Describe(r);
  EXPECT_THAT(r.out, HasSubstr("E-STOPPED"));
  r = Donctl({"robot", "capture", "--out", (root_ / "stopped").string()});
  EXPECT_EQ(r.code, 4) << Describe(r);
  EXPECT_THAT(r.err, HasSubstr("FAILED_PRECONDITION"));
  EXPECT_THAT(r.err, HasSubstr("donctl robot reset"));
  r = Donctl({"--json", "robot", "status"});
  EXPECT_TRUE(Parse<don::v1::RobotStatus>(r).estopped());

  r = Donctl({"robot", "reset"});
  ASSERT_EQ(r.code, 0) << Describe(r);
  EXPECT_THAT(r.out, HasSubstr("ready"));
  r = Donctl({"--json", "robot", "status"});
  EXPECT_FALSE(Parse<don::v1::RobotStatus>(r).estopped());

  const fs::path prefix = root_ / "frames" / "c";
  r = Donctl({"robot", "capture", "--out", prefix.string()});
  ASSERT_EQ(r.code, 0) << Describe(r);
  EXPECT_THAT(r.out, HasSubstr("captured 160x120"));
  const cv::Mat rgb = cv::imread(prefix.string() + "_rgb.png", cv::IMREAD_UNCHANGED);
  const cv::Mat depth = cv::imread(prefix.string() + "_depth.png", cv::IMREAD_UNCHANGED);
  EXPECT_EQ(rgb.type(), CV_8UC3);
  EXPECT_EQ(rgb.cols, 160);
  EXPECT_EQ(depth.type(), CV_16UC1);
  EXPECT_GT(cv::countNonZero(depth), 0);

  r = Donctl({"robot", "gripper", "close"});
  ASSERT_EQ(r.code, 0) << Describe(r);
  EXPECT_THAT(r.out, HasSubstr("gripper closed"));
  EXPECT_EQ(Donctl({"robot", "gripper", "sideways"}).code, 2);
}

TEST_F(DonctlTest, RobotCalibrateStoresAndShowsTheCalibration) {
  ASSERT_NO_FATAL_FAILURE(StartServer());
  Result r = Donctl({"robot", "calibration"});
  EXPECT_EQ(r.code, 3) << Describe(r);
  EXPECT_THAT(r.err, HasSubstr("no hand-eye calibration is stored yet"));

  r = Donctl({"robot", "calibrate"});
  ASSERT_EQ(r.code, 0) << Describe(r);
  EXPECT_THAT(r.err, HasSubstr("calibrating: jobs/"));
  EXPECT_THAT(r.out, HasSubstr("X_EC:"));
  EXPECT_THAT(r.out, HasSubstr("of 16 views"));
  EXPECT_THAT(r.out, HasSubstr("1-sigma: rotation"));
  EXPECT_THAT(r.out, HasSubstr("stored and in use"));

  r = Donctl({"--json", "robot", "calibrate", "--views=8", "--seed=2"});
  ASSERT_EQ(r.code, 0) << Describe(r);
  const auto job = Parse<don::v1::Job>(r);
  EXPECT_EQ(job.state(), don::v1::JOB_STATE_SUCCEEDED);
  EXPECT_EQ(job.calibration().views_planned(), 8);
  EXPECT_GT(job.calibration().rms_px(), 0);
  // The camera sits where it should (no mount error here): the calibration barely moves it.
  EXPECT_LT(job.calibration().change_rotation_deg(), 0.5);
  EXPECT_LT(job.calibration().change_translation_mm(), 3);
  r = Donctl({"--json", "robot", "calibration"});
  ASSERT_EQ(r.code, 0) << Describe(r);
  EXPECT_EQ(Parse<don::v1::HandEyeCalibration>(r).SerializeAsString(),
            job.calibration().SerializeAsString());
  r = Donctl({"--json", "robot", "status"});
  EXPECT_EQ(Parse<don::v1::RobotStatus>(r).x_ec().SerializeAsString(),
            job.calibration().x_ec().SerializeAsString());

  r = Donctl({"robot", "calibrate", "--board=9x7"});
  EXPECT_EQ(r.code, 2) << Describe(r);
  EXPECT_THAT(r.err, HasSubstr("check --board"));
  EXPECT_EQ(Donctl({"robot", "calibrate", "--board=nine"}).code, 2);
  r = Donctl({"robot", "calibrate", "--board-center=0.6,0.7,0"});
  EXPECT_EQ(r.code, 4) << Describe(r);
  EXPECT_THAT(r.err, HasSubstr("was found in none of the 16 views"));
  ASSERT_EQ(Donctl({"robot", "estop"}).code, 0);
  r = Donctl({"robot", "calibrate"});
  EXPECT_EQ(r.code, 4) << Describe(r);
  EXPECT_THAT(r.err, HasSubstr("donctl robot reset"));
}

TEST_F(DonctlTest, GraspReferenceAndPoint) {
  const std::vector<std::string> scenes =
      don::server::testing::ImportProcessedScenes(root_ / "data", 2);
  ASSERT_EQ(scenes.size(), 2u);
  ASSERT_NO_FATAL_FAILURE(StartServer());
  Result r = Donctl({"grasp", "references"});
  if (r.code != 0 && r.err.find("UNIMPLEMENTED") != std::string::npos) {
    GTEST_SKIP() << "this don_server does not implement GraspingService yet (UNIMPLEMENTED); "
                    "the test runs once it does";
  }
  ASSERT_EQ(r.code, 0) << Describe(r);
  r = Donctl({"train", "--scene=box0", "--scene=box1", "--steps=4", "--image-width=64",
              "--descriptor-dim=3", "--backbone=resnet18", "--pairs-per-step=1",
              "--matches-per-pair=200", "--min-pair-distance-m=0.05", "--seed=3"});
  ASSERT_EQ(r.code, 0) << Describe(r);
  const std::string model = r.out.substr(0, r.out.find(' '));

  r = Donctl({"--json", "grasp", "reference", "--model", model, "--frame",
              scenes[0] + "/frames/0", "--u=32", "--v=24", "--name=box corner"});
  ASSERT_EQ(r.code, 0) << Describe(r);
  const auto reference = Parse<don::v1::Reference>(r);
  EXPECT_THAT(reference.name(), ::testing::StartsWith("references/"));
  EXPECT_EQ(reference.u(), 32);
  EXPECT_EQ(reference.display_name(), "box corner");
  r = Donctl({"grasp", "show", reference.name()});
  EXPECT_EQ(r.code, 0) << Describe(r);
  EXPECT_THAT(r.out, HasSubstr("pixel (32, 24)"));
  EXPECT_EQ(Donctl({"grasp", "show", "references/nope"}).code, 3);

  // The fresh server's simulated table is empty: nothing to find, and the error says how to
  // place the object (issue 26).
  r = Donctl({"grasp", "point", reference.name(), "--views=2", "--threshold=1000"});
  EXPECT_EQ(r.code, 4) << Describe(r);
  EXPECT_THAT(r.err, HasSubstr("--sim-trial"));
  // A short collection leaves a mug on the table. Any answer the server gives then (a grasp,
  // or none) is fine here; what is checked is that donctl reports it with the documented exit
  // codes.
  r = Donctl({"scenes", "collect", "--object=mug", "--scan-duration-s=0.3", "--seed=5"});
  ASSERT_EQ(r.code, 0) << Describe(r);
  r = Donctl({"--json", "grasp", "point", reference.name(), "--views=2", "--threshold=1000"});
  ASSERT_TRUE(r.code == 0 || r.code == 5) << Describe(r);
  google::protobuf::Struct point;
  ASSERT_TRUE(google::protobuf::util::JsonStringToMessage(r.out, &point).ok()) << r.out;
  EXPECT_NE(point.fields().at("outcome").string_value(), "OUTCOME_UNSPECIFIED");
  // A second, closer look: reported once a point is located.
  r = Donctl({"--json", "grasp", "point", reference.name(), "--views=2", "--threshold=1000",
              "--min-agreeing-views=1", "--look-closer", "--look-closer-mode=locate"});
  ASSERT_TRUE(r.code == 0 || r.code == 5) << Describe(r);
  ASSERT_TRUE(google::protobuf::util::JsonStringToMessage(r.out, &point).ok()) << r.out;
  EXPECT_EQ(point.fields().contains("closer"), point.fields().contains("point")) << r.out;
  // Retries that search again: the flag reaches the server (an attempt from a rescan, if any,
  // is listed with its scan).
  r = Donctl({"--json", "grasp", "point", reference.name(), "--views=2", "--threshold=1000",
              "--min-agreeing-views=1", "--execute", "--max-attempts=2", "--retry-rescan"});
  ASSERT_TRUE(r.code == 0 || r.code == 5) << Describe(r);
  ASSERT_TRUE(google::protobuf::util::JsonStringToMessage(r.out, &point).ok()) << r.out;
  if (point.fields().contains("attempts")) {
    const auto& attempts = point.fields().at("attempts").list_value();
    EXPECT_LE(attempts.values_size(), 2) << r.out;
    if (attempts.values_size() == 2) {
      EXPECT_EQ(attempts.values(1).struct_value().fields().at("scan").number_value(), 1) << r.out;
    }
  }
  r = Donctl({"grasp", "point", reference.name(), "--look-closer-mode=sideways"});
  EXPECT_EQ(r.code, 2) << Describe(r);
  EXPECT_THAT(r.err, HasSubstr("--look-closer-mode is 'sideways'"));
  EXPECT_EQ(Donctl({"grasp", "delete", reference.name()}).code, 0);
}

// --- scenes import -----------------------------------------------------------------------

TEST_F(DonctlTest, ImportsACapturedSceneFolderThatThenAppearsInTheList) {
  // A scene folder in the DON layout, as a client's own camera rig would write it (the test
  // scenes are simulated captures, 64x48).
  const std::vector<fs::path> captured =
      don::training::testing::MakeProcessedScenes(root_ / "capture", 1, 0.1, 2.0);
  ASSERT_EQ(captured.size(), 1u);
  auto source = don::scene::SceneLog::Open(captured[0]);
  ASSERT_TRUE(source.ok()) << source.status();
  const int frames = static_cast<int>(source->frames().size());
  ASSERT_GT(frames, 1);
  ASSERT_NO_FATAL_FAILURE(StartServer());

  Result r = Donctl({"scenes", "import", captured[0].string()});
  ASSERT_EQ(r.code, 0) << Describe(r);
  ASSERT_THAT(r.out, ::testing::StartsWith("scenes/"));
  const std::string scene = r.out.substr(0, r.out.find('\n'));
  EXPECT_THAT(r.err, HasSubstr("importing " + captured[0].string() + ": " +
                               std::to_string(frames) + "/" + std::to_string(frames) +
                               " frames"));
  EXPECT_THAT(r.err, HasSubstr("imported " + std::to_string(frames) + " frames (64x48)"));

  r = Donctl({"--json", "scenes", "list"});
  ASSERT_EQ(r.code, 0) << Describe(r);
  const auto listed = Parse<don::v1::ListScenesResponse>(r);
  ASSERT_EQ(listed.scenes_size(), 1);
  EXPECT_EQ(listed.scenes(0).name(), scene);
  EXPECT_EQ(listed.scenes(0).frame_count(), frames);
  r = Donctl({"--json", "scenes", "get", scene});
  ASSERT_EQ(r.code, 0) << Describe(r);
  const auto got = Parse<don::v1::Scene>(r);
  EXPECT_EQ(got.camera().width(), 64);
  EXPECT_NEAR(got.camera().fx(), source->camera().fx(), 1e-9);

  // The stored frames are the folder's, renumbered 0, 1, ... in index order, poses included.
  auto stored = don::scene::SceneLog::Open(root_ / "data" / scene);
  ASSERT_TRUE(stored.ok()) << stored.status();
  ASSERT_EQ(static_cast<int>(stored->frames().size()), frames);
  for (int i : {0, frames - 1}) {
    const int original = source->frames()[i].index;
    const cv::Mat a = source->ReadRgb(original).value(), b = stored->ReadRgb(i).value();
    EXPECT_EQ(cv::norm(a, b, cv::NORM_INF), 0) << "frame " << i;
    const cv::Mat da = source->ReadDepthMm(original).value(), db = stored->ReadDepthMm(i).value();
    EXPECT_EQ(cv::norm(da, db, cv::NORM_INF), 0) << "frame " << i;
    EXPECT_TRUE(source->frames()[i].X_WC.isApprox(stored->frames()[i].X_WC, 1e-9));
  }

  // Retrying with the same --request-id stores nothing new.
  r = Donctl({"scenes", "import", captured[0].string(), "--request-id=retry-me"});
  ASSERT_EQ(r.code, 0) << Describe(r);
  const std::string second = r.out.substr(0, r.out.find('\n'));
  r = Donctl({"scenes", "import", captured[0].string(), "--request-id=retry-me"});
  ASSERT_EQ(r.code, 0) << Describe(r);
  EXPECT_EQ(r.out.substr(0, r.out.find('\n')), second);
  r = Donctl({"--json", "scenes", "list"});
  EXPECT_EQ(Parse<don::v1::ListScenesResponse>(r).scenes_size(), 2);
}

TEST_F(DonctlTest, ImportOfAMalformedFolderSaysWhatIsWrongAndStoresNothing) {
  const std::vector<fs::path> captured =
      don::training::testing::MakeProcessedScenes(root_ / "capture", 1, 0.1, 2.0);
  ASSERT_EQ(captured.size(), 1u);
  const fs::path images = captured[0] / "processed" / "images";
  ASSERT_NO_FATAL_FAILURE(StartServer());

  Result r = Donctl({"scenes", "import", (root_ / "nowhere").string()});
  EXPECT_EQ(r.code, 2) << Describe(r);
  EXPECT_THAT(r.err, HasSubstr("is not a folder"));
  EXPECT_THAT(r.err, HasSubstr("processed/images/camera_info.yaml"));  // the hint: the layout

  fs::create_directories(root_ / "empty" / "processed" / "images");
  r = Donctl({"scenes", "import", (root_ / "empty").string()});
  EXPECT_EQ(r.code, 2) << Describe(r);
  EXPECT_THAT(r.err, HasSubstr("camera_info.yaml is missing"));

  // A frame whose RGB image is gone: named, and nothing is imported.
  auto log = don::scene::SceneLog::Open(captured[0]);
  ASSERT_TRUE(log.ok());
  const don::scene::FrameRecord last = log->frames().back();
  fs::rename(images / last.rgb_filename, root_ / "moved.png");
  r = Donctl({"scenes", "import", captured[0].string()});
  EXPECT_EQ(r.code, 2) << Describe(r);
  EXPECT_THAT(r.err, HasSubstr("frame " + std::to_string(last.index)));
  EXPECT_THAT(r.err, HasSubstr("nothing was imported"));
  // An image of the wrong size.
  cv::imwrite((images / last.rgb_filename).string(), cv::Mat(10, 10, CV_8UC3, cv::Scalar(1, 2, 3)));
  r = Donctl({"scenes", "import", captured[0].string()});
  EXPECT_EQ(r.code, 2) << Describe(r);
  EXPECT_THAT(r.err, HasSubstr("frame " + std::to_string(last.index)));
  fs::rename(root_ / "moved.png", images / last.rgb_filename);
  // A broken pose file.
  const std::string poses = ReadFile(images / "pose_data.yaml");
  {
    std::ofstream out(images / "pose_data.yaml");
    out << "0: {camera_to_world: {quaternion: {w: 3, x: 0, y: 0, z: 0}, "
           "translation: {x: 0, y: 0, z: 0}}}\n";
  }
  r = Donctl({"scenes", "import", captured[0].string()});
  EXPECT_EQ(r.code, 2) << Describe(r);
  EXPECT_THAT(r.err, HasSubstr("malformed scene folder"));
  EXPECT_THAT(r.err, HasSubstr("quaternion"));

  r = Donctl({"--json", "scenes", "list"});
  ASSERT_EQ(r.code, 0) << Describe(r);
  EXPECT_EQ(Parse<don::v1::ListScenesResponse>(r).scenes_size(), 0);
}

// --- token and TLS flags -----------------------------------------------------------------

constexpr char kToken[] = "donctl-test-token-0123456789";

TEST_F(DonctlTest, TokenFlagsAndEnvironmentAttachTheBearerToken) {
  {
    std::ofstream out(root_ / "token");
    out << kToken << "\n";
  }
  ASSERT_NO_FATAL_FAILURE(StartServer({"--token_file=" + (root_ / "token").string()}));

  Result r = Donctl({"robot", "estop"});
  EXPECT_EQ(r.code, 1) << Describe(r);
  EXPECT_THAT(r.err, HasSubstr("UNAUTHENTICATED"));
  EXPECT_THAT(r.err, HasSubstr("header is missing"));
  EXPECT_THAT(r.err, HasSubstr("hint: this call needs the server's token: pass --token-file"));
  r = Donctl({"--token=wrong-token-wrong-token", "robot", "status"});
  EXPECT_EQ(r.code, 1) << Describe(r);
  EXPECT_THAT(r.err, HasSubstr("wrong token"));
  EXPECT_THAT(r.err, HasSubstr("the token was refused"));

  // Read-only calls need no token.
  r = Donctl({"scenes", "list"});
  EXPECT_EQ(r.code, 0) << Describe(r);

  r = Donctl({"--token-file=" + (root_ / "token").string(), "robot", "status"});
  EXPECT_EQ(r.code, 0) << Describe(r);
  r = Donctl({"robot", "estop", "--token", kToken});  // flags may follow the command words
  EXPECT_EQ(r.code, 0) << Describe(r);
  env_["DON_TOKEN"] = kToken;
  r = Donctl({"--json", "robot", "reset"});
  EXPECT_EQ(r.code, 0) << Describe(r);
  EXPECT_FALSE(Parse<don::v1::RobotStatus>(r).estopped());
  env_.clear();

  // Bad token flags are usage errors.
  r = Donctl({"--token-file=" + (root_ / "missing").string(), "robot", "status"});
  EXPECT_EQ(r.code, 2) << Describe(r);
  EXPECT_THAT(r.err, HasSubstr("--token-file"));
  EXPECT_THAT(r.err, HasSubstr("cannot be read"));
  r = Donctl({"--token=a", "--token-file=" + (root_ / "token").string(), "robot", "status"});
  EXPECT_EQ(r.code, 2) << Describe(r);
  EXPECT_THAT(r.err, HasSubstr("not both"));
}

TEST_F(DonctlTest, TlsCaConnectsToATlsServer) {
  const std::string openssl =
      "openssl req -x509 -newkey rsa:2048 -nodes -days 2 -subj /CN=localhost "
      "-addext subjectAltName=DNS:localhost,IP:127.0.0.1 -keyout " +
      (root_ / "key.pem").string() + " -out " + (root_ / "cert.pem").string() + " >" +
      (root_ / "openssl.log").string() + " 2>&1";
  ASSERT_EQ(std::system(openssl.c_str()), 0) << ReadFile(root_ / "openssl.log");
  ASSERT_NO_FATAL_FAILURE(StartServer({"--tls_cert_file=" + (root_ / "cert.pem").string(),
                                       "--tls_key_file=" + (root_ / "key.pem").string()}));
  Result r = Donctl({"--tls-ca=" + (root_ / "cert.pem").string(), "scenes", "list"});
  EXPECT_EQ(r.code, 0) << Describe(r);
  EXPECT_THAT(r.out, HasSubstr("no scenes"));
  r = Donctl({"--timeout-s=5", "scenes", "list"});  // plaintext to a TLS port
  EXPECT_EQ(r.code, 1) << Describe(r);
  r = Donctl({"--tls-ca=" + (root_ / "openssl.log").string(), "scenes", "list"});
  EXPECT_EQ(r.code, 2) << Describe(r);
  EXPECT_THAT(r.err, HasSubstr("holds no PEM certificate"));
}

}  // namespace
