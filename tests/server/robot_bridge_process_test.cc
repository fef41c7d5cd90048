// The remote robot path end to end: don_robot_bridge (the simulator served over the RobotBridge
// protocol) and don_server --robot=bridge:127.0.0.1:PORT as two separate processes on loopback
// ports, driven through the server's RobotService and SceneService with the generated clients
// (robot status, move, capture, gripper, e-stop and reset; a CollectScenes scan of the table).
// Also: the bridge killed under a running server (clear errors, no hang, the e-stop still
// latches, and the server recovers when a bridge comes back), and a server started with no
// bridge to reach.

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <string>
#include <thread>
#include <vector>

#include "core/geometry/rigid_transform.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "proto/don/v1/jobs.grpc.pb.h"
#include "proto/don/v1/robot.grpc.pb.h"
#include "proto/don/v1/scenes.grpc.pb.h"
#include "server/proto_convert.h"

namespace don::server {
namespace {
namespace fs = std::filesystem;
using std::chrono::milliseconds;
using std::chrono::steady_clock;

double SecondsSince(steady_clock::time_point start) {
  return std::chrono::duration<double>(steady_clock::now() - start).count();
}

/// A child process (stderr appended to `log_path`) that writes its bound port to
/// `port_file`; port() waits up to 90 s for it (0 if it never came, e.g. the process exited):
/// a loaded two-core machine takes tens of seconds to load a server's ~400 shared libraries.
class ChildProcess {
 public:
  ChildProcess(const std::vector<std::string>& argv, const fs::path& log_path,
               const fs::path& port_file)
      : port_file_(port_file) {
    fs::remove(port_file_);
    pid_ = fork();
    if (pid_ == 0) {
      const int fd = open(log_path.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
      dup2(fd, STDERR_FILENO);
      std::vector<char*> args;
      for (const std::string& arg : argv) args.push_back(const_cast<char*>(arg.c_str()));
      args.push_back(nullptr);
      execv(args[0], args.data());
      _exit(127);
    }
  }
  ~ChildProcess() {
    if (pid_ > 0) Signal(SIGKILL);
    fs::remove(port_file_);
  }
  int port() {
    for (int i = 0; i < 9000 && port_ == 0 && pid_ > 0; ++i) {
      std::ifstream in(port_file_);
      if (!(in >> port_)) port_ = 0;
      if (port_ == 0) {
        if (waitpid(pid_, &exit_status_, WNOHANG) == pid_) pid_ = -1;  // exited early
        std::this_thread::sleep_for(milliseconds(10));
      }
    }
    return port_;
  }
  /// Sends `signal` and returns the exit status (or -signal).
  int Signal(int signal) {
    if (pid_ > 0) {
      kill(pid_, signal);
      waitpid(pid_, &exit_status_, 0);
      pid_ = -1;
    }
    return ExitCode();
  }
  /// Waits up to `timeout` for the process to exit; its exit code, or -1000 if it still runs.
  int WaitExit(std::chrono::seconds timeout) {
    const auto start = steady_clock::now();
    while (pid_ > 0 && steady_clock::now() - start < timeout) {
      if (waitpid(pid_, &exit_status_, WNOHANG) == pid_) {
        pid_ = -1;
        break;
      }
      std::this_thread::sleep_for(milliseconds(10));
    }
    return pid_ > 0 ? -1000 : ExitCode();
  }

 private:
  int ExitCode() const {
    return WIFEXITED(exit_status_) ? WEXITSTATUS(exit_status_) : -WTERMSIG(exit_status_);
  }
  pid_t pid_ = -1;
  int port_ = 0;
  int exit_status_ = 0;
  fs::path port_file_;
};

class RobotBridgeProcessTest : public ::testing::Test {
 protected:
  void SetUp() override {
    root_ = fs::temp_directory_path() /
            ("don_robot_bridge_process_" + std::to_string(getpid()) + "_" +
             ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(root_);
    fs::create_directories(root_);
  }
  void TearDown() override {
    server_.reset();
    bridge_.reset();
    fs::remove_all(root_);
  }

  /// Starts don_robot_bridge (160x120 camera) on `address`; its port.
  int StartBridge(const std::string& address = "127.0.0.1:0") {
    bridge_.reset();  // first: its destructor removes the port file the new one will write
    bridge_ = std::make_unique<ChildProcess>(
        std::vector<std::string>{DON_ROBOT_BRIDGE_PATH, "--address=" + address,
                                 "--camera_scale=0.25", "--seed=4",
                                 "--port_file=" + (root_ / "bridge.port").string()},
        root_ / "bridge.log", root_ / "bridge.port");
    return bridge_->port();
  }
  /// Starts don_server with --robot=bridge:127.0.0.1:`bridge_port`; its port (0 if it exited).
  int StartServer(int bridge_port) {
    server_.reset();
    server_ = std::make_unique<ChildProcess>(
        std::vector<std::string>{DON_SERVER_PATH, "--data_dir=" + (root_ / "data").string(),
                                 "--address=127.0.0.1:0",
                                 "--robot=bridge:127.0.0.1:" + std::to_string(bridge_port),
                                 "--shutdown_grace_s=0",
                                 "--port_file=" + (root_ / "server.port").string()},
        root_ / "server.log", root_ / "server.port");
    const int port = server_->port();
    if (port > 0) {
      grpc::ChannelArguments arguments;
      arguments.SetMaxReceiveMessageSize(64 << 20);
      auto channel = grpc::CreateCustomChannel("127.0.0.1:" + std::to_string(port),
                                               grpc::InsecureChannelCredentials(), arguments);
      robot_ = v1::RobotService::NewStub(channel);
      scenes_ = v1::SceneService::NewStub(channel);
    }
    return port;
  }
  std::string Log(const char* name) const {
    std::ifstream in(root_ / name);
    return std::string(std::istreambuf_iterator<char>(in), {});
  }

  /// RobotService calls with a 20 s deadline (no test call may hang).
  template <typename Request, typename Response, typename Method>
  grpc::Status Call(Method method, const Request& request, Response* response) {
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(20));
    return ((*robot_).*method)(&context, request, response);
  }
  grpc::Status GetStatus(v1::RobotStatus* status) {
    return Call(&v1::RobotService::Stub::GetStatus, v1::GetRobotStatusRequest(), status);
  }
  grpc::Status MoveCamera(const geometry::RigidTransform& X_WC, v1::RobotStatus* status) {
    v1::MoveCameraRequest request;
    PoseToProto(X_WC, request.mutable_x_wc());
    return Call(&v1::RobotService::Stub::MoveCamera, request, status);
  }
  grpc::Status EStop(v1::RobotStatus* status) {
    return Call(&v1::RobotService::Stub::EStop, v1::EStopRequest(), status);
  }
  grpc::Status Reset(v1::RobotStatus* status) {
    return Call(&v1::RobotService::Stub::Reset, v1::ResetRequest(), status);
  }

  fs::path root_;
  std::unique_ptr<ChildProcess> bridge_, server_;
  std::unique_ptr<v1::RobotService::Stub> robot_;
  std::unique_ptr<v1::SceneService::Stub> scenes_;
};

// A camera pose looking down at the table's centre from 0.5 m (the sim's table centre is what
// GetInfo reports; any reachable view will do for the round trip).
geometry::RigidTransform AView() {
  const Eigen::Vector3d target_W(0.6, 0.0, 0.0);
  return geometry::LookAt(target_W + Eigen::Vector3d(-0.25, 0.1, 0.45), target_W);
}

TEST_F(RobotBridgeProcessTest, TheServersRobotCallsGoThroughTheBridge) {
  const int bridge_port = StartBridge();
  ASSERT_GT(bridge_port, 0) << Log("bridge.log");
  ASSERT_GT(StartServer(bridge_port), 0) << Log("server.log");
  const std::string bridge_name = "bridge:127.0.0.1:" + std::to_string(bridge_port);

  v1::RobotStatus status;
  ASSERT_TRUE(GetStatus(&status).ok()) << Log("server.log");
  EXPECT_EQ(status.backend(), bridge_name);
  EXPECT_FALSE(status.estopped());
  EXPECT_EQ(status.camera().width(), 160);  // the bridge's camera, not a local simulator's
  EXPECT_EQ(status.camera().height(), 120);

  // Move, then capture: the pose goes to the bridge and comes back with the frame.
  const geometry::RigidTransform X_WC = AView();
  grpc::Status moved = MoveCamera(X_WC, &status);
  ASSERT_TRUE(moved.ok()) << moved.error_message();
  auto reported = PoseFromProto(&status.x_wc(), "X_WC");
  ASSERT_TRUE(reported.ok());
  EXPECT_TRUE(reported->isApprox(X_WC, 1e-9));
  v1::CaptureResponse capture;
  grpc::Status captured =
      Call(&v1::RobotService::Stub::Capture, v1::CaptureRequest(), &capture);
  ASSERT_TRUE(captured.ok()) << captured.error_message();
  EXPECT_EQ(capture.rgb().width(), 160);
  EXPECT_EQ(capture.rgb().height(), 120);
  EXPECT_EQ(capture.rgb().encoding(), v1::Image::ENCODING_RGB8);
  EXPECT_EQ(capture.rgb().data().size(), 160u * 120u * 3u);
  EXPECT_EQ(capture.depth().encoding(), v1::Image::ENCODING_DEPTH16_MM);
  EXPECT_EQ(capture.depth().data().size(), 160u * 120u * 2u);
  auto frame_X_WC = PoseFromProto(&capture.x_wc(), "X_WC");
  ASSERT_TRUE(frame_X_WC.ok());
  EXPECT_TRUE(frame_X_WC->isApprox(X_WC, 1e-9));
  EXPECT_GT(capture.timestamp_ns(), 0);
  // The table is in view: most depth pixels hold a measurement near 0.5 m.
  const auto* depth = reinterpret_cast<const uint16_t*>(capture.depth().data().data());
  int near_half_metre = 0;
  for (int i = 0; i < 160 * 120; ++i) near_half_metre += depth[i] > 300 && depth[i] < 900;
  EXPECT_GT(near_half_metre, 160 * 120 / 2);

  // Out of reach: the bridge's INVALID_ARGUMENT, named by the server's field.
  v1::MoveEndEffectorRequest far;
  PoseToProto(geometry::RigidTransform(Eigen::Translation3d(5, 0, 0.5)), far.mutable_x_we());
  grpc::Status refused = Call(&v1::RobotService::Stub::MoveEndEffector, far, &status);
  EXPECT_EQ(refused.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(refused.error_message().rfind("X_WE: ", 0), 0u) << refused.error_message();

  v1::SetGripperRequest close;
  close.set_closed(true);
  ASSERT_TRUE(Call(&v1::RobotService::Stub::SetGripper, close, &status).ok());
  EXPECT_TRUE(status.gripper_closed());

  // E-stop latches (on the bridge too: a second client of the server sees it), motion and
  // capture are refused, Reset clears it and reopens the gripper.
  ASSERT_TRUE(EStop(&status).ok());
  EXPECT_TRUE(status.estopped());
  EXPECT_EQ(MoveCamera(X_WC, &status).error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  EXPECT_EQ(Call(&v1::RobotService::Stub::Capture, v1::CaptureRequest(), &capture).error_code(),
            grpc::StatusCode::FAILED_PRECONDITION);
  EXPECT_EQ(Call(&v1::RobotService::Stub::SetGripper, close, &status).error_code(),
            grpc::StatusCode::FAILED_PRECONDITION);
  ASSERT_TRUE(GetStatus(&status).ok());
  EXPECT_TRUE(status.estopped());
  ASSERT_TRUE(Reset(&status).ok());
  EXPECT_FALSE(status.estopped());
  EXPECT_FALSE(status.gripper_closed());
  EXPECT_TRUE(MoveCamera(X_WC, &status).ok());

  EXPECT_NE(Log("server.log").find("robot_bridge_connected"), std::string::npos);
  EXPECT_EQ(server_->Signal(SIGTERM), 0) << Log("server.log");
  EXPECT_EQ(bridge_->Signal(SIGTERM), 0) << Log("bridge.log");
}

TEST_F(RobotBridgeProcessTest, CollectScenesScansTheBridgedTableAsItIs) {
  const int bridge_port = StartBridge();
  ASSERT_GT(bridge_port, 0) << Log("bridge.log");
  ASSERT_GT(StartServer(bridge_port), 0) << Log("server.log");
  auto submit = [&](const v1::CollectScenesRequest& request, v1::Job* job) {
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(20));
    return scenes_->CollectScenes(&context, request, job);
  };
  // Placing objects needs the simulator: refused with the reason, not queued.
  v1::CollectScenesRequest with_objects;
  with_objects.add_objects("mug");
  v1::Job job;
  grpc::Status refused = submit(with_objects, &job);
  EXPECT_EQ(refused.error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  EXPECT_NE(refused.error_message().find("--robot=sim"), std::string::npos)
      << refused.error_message();
  EXPECT_NE(refused.error_message().find("ImportScene"), std::string::npos);
  v1::CollectScenesRequest two_scenes;
  two_scenes.set_scene_count(2);
  refused = submit(two_scenes, &job);
  EXPECT_EQ(refused.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(refused.error_message().rfind("scene_count", 0), 0u) << refused.error_message();

  // No objects: one scan of the table through the bridge.
  v1::CollectScenesRequest scan;
  scan.set_scan_duration_s(1.0);
  scan.set_seed(7);
  grpc::Status submitted = submit(scan, &job);
  ASSERT_TRUE(submitted.ok()) << submitted.error_message();
  auto jobs = v1::JobService::NewStub(grpc::CreateChannel(
      "127.0.0.1:" + std::to_string(server_->port()), grpc::InsecureChannelCredentials()));
  for (int i = 0; i < 3000; ++i) {
    grpc::ClientContext context;
    v1::GetJobRequest request;
    request.set_name(job.name());
    ASSERT_TRUE(jobs->GetJob(&context, request, &job).ok());
    if (job.state() != v1::JOB_STATE_QUEUED && job.state() != v1::JOB_STATE_RUNNING) break;
    std::this_thread::sleep_for(milliseconds(20));
  }
  ASSERT_EQ(job.state(), v1::JOB_STATE_SUCCEEDED) << job.DebugString() << Log("server.log");
  ASSERT_EQ(job.collect_scenes().scenes_size(), 1);
  grpc::ClientContext context;
  v1::GetSceneRequest get;
  get.set_name(job.collect_scenes().scenes(0));
  v1::Scene scene;
  ASSERT_TRUE(scenes_->GetScene(&context, get, &scene).ok());
  EXPECT_GT(scene.frame_count(), 3);
  EXPECT_EQ(scene.camera().width(), 160);
  EXPECT_EQ(scene.objects_size(), 0);  // nobody told the server what is on the table
  const fs::path scene_dir = root_ / "data" / "scenes" / scene.name().substr(7);
  int rgb_files = 0;
  for (const auto& entry : fs::directory_iterator(scene_dir / "processed" / "images")) {
    rgb_files += entry.path().string().find("_rgb.png") != std::string::npos;
  }
  EXPECT_EQ(rgb_files, scene.frame_count());
  EXPECT_TRUE(fs::exists(scene_dir / "processed" / "images" / "pose_data.yaml"));
  EXPECT_FALSE(fs::exists(scene_dir / "ground_truth" / "world.yaml"));  // not the simulator's
  EXPECT_EQ(server_->Signal(SIGTERM), 0) << Log("server.log");
}

TEST_F(RobotBridgeProcessTest, AKilledBridgeGivesClearErrorsAndTheEStopStillLatches) {
  const int bridge_port = StartBridge();
  ASSERT_GT(bridge_port, 0) << Log("bridge.log");
  ASSERT_GT(StartServer(bridge_port), 0) << Log("server.log");
  v1::RobotStatus status;
  ASSERT_TRUE(GetStatus(&status).ok());
  bridge_->Signal(SIGKILL);

  const std::string address = "127.0.0.1:" + std::to_string(bridge_port);
  auto start = steady_clock::now();
  grpc::Status got = GetStatus(&status);
  EXPECT_LT(SecondsSince(start), 3.0);
  EXPECT_EQ(got.error_code(), grpc::StatusCode::UNAVAILABLE);
  EXPECT_NE(got.error_message().find("robot bridge at " + address), std::string::npos)
      << got.error_message();
  start = steady_clock::now();
  grpc::Status moved = MoveCamera(AView(), &status);
  EXPECT_LT(SecondsSince(start), 3.0);
  EXPECT_EQ(moved.error_code(), grpc::StatusCode::UNAVAILABLE) << moved.error_message();

  // EStop returns at once; its status says the bridge could not be reached, and the server
  // refuses motion from now on whatever the bridge does.
  start = steady_clock::now();
  grpc::Status stopped = EStop(&status);
  EXPECT_LT(SecondsSince(start), 2.0);
  EXPECT_EQ(stopped.error_code(), grpc::StatusCode::UNAVAILABLE) << stopped.error_message();
  EXPECT_EQ(MoveCamera(AView(), &status).error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  EXPECT_EQ(Reset(&status).error_code(), grpc::StatusCode::UNAVAILABLE);

  // A bridge comes back on the same port: the latch holds until Reset, which reaches it.
  ASSERT_EQ(StartBridge(address), bridge_port) << Log("bridge.log");
  grpc::Status reachable;
  for (int i = 0; i < 100; ++i) {  // the channel reconnects within its 1 s backoff
    reachable = GetStatus(&status);
    if (reachable.ok()) break;
    std::this_thread::sleep_for(milliseconds(50));
  }
  ASSERT_TRUE(reachable.ok()) << reachable.error_message();
  EXPECT_TRUE(status.estopped());  // the server's latch, though the new bridge never was
  EXPECT_EQ(MoveCamera(AView(), &status).error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  ASSERT_TRUE(Reset(&status).ok());
  EXPECT_FALSE(status.estopped());
  EXPECT_TRUE(MoveCamera(AView(), &status).ok());
  EXPECT_NE(Log("server.log").find("robot_bridge_estop_not_delivered"), std::string::npos);
}

TEST_F(RobotBridgeProcessTest, AServerWithNoBridgeToReachExitsWithTheReason) {
  // A port that was just free.
  const int bridge_port = StartBridge();
  ASSERT_GT(bridge_port, 0) << Log("bridge.log");
  bridge_->Signal(SIGKILL);
  const auto start = steady_clock::now();
  EXPECT_EQ(StartServer(bridge_port), 0);
  EXPECT_EQ(server_->WaitExit(std::chrono::seconds(90)), 1) << Log("server.log");
  // Library loading plus the 5 s connect timeout: well under the 90 s a hang would take.
  EXPECT_LT(SecondsSince(start), 80.0);
  EXPECT_NE(Log("server.log").find("robot bridge at 127.0.0.1:" + std::to_string(bridge_port)),
            std::string::npos)
      << Log("server.log");

  // A malformed --robot value: usage error naming the flag.
  ChildProcess bad({DON_SERVER_PATH, "--data_dir=" + (root_ / "data2").string(),
                    "--robot=bridge:localhost"},
                   root_ / "bad.log", root_ / "bad.port");
  EXPECT_EQ(bad.WaitExit(std::chrono::seconds(90)), 2);
  EXPECT_NE(Log("bad.log").find("--robot=bridge:localhost"), std::string::npos) << Log("bad.log");
}

TEST_F(RobotBridgeProcessTest, TheBridgeRejectsBadFlagsWithUsage) {
  ChildProcess bad({DON_ROBOT_BRIDGE_PATH, "--camera_scale=3"}, root_ / "bad.log",
                   root_ / "bad.port");
  EXPECT_EQ(bad.WaitExit(std::chrono::seconds(90)), 2);
  EXPECT_NE(Log("bad.log").find("--camera_scale"), std::string::npos) << Log("bad.log");
  ChildProcess unknown({DON_ROBOT_BRIDGE_PATH, "--objects=no_such_object",
                        "--address=127.0.0.1:0"},
                       root_ / "unknown.log", root_ / "unknown.port");
  EXPECT_EQ(unknown.WaitExit(std::chrono::seconds(90)), 2);
  EXPECT_NE(Log("unknown.log").find("no_such_object"), std::string::npos) << Log("unknown.log");
}

// Strict flags: a malformed or non-loopback address is refused with exit code 2 and a message
// naming it; a second bridge on a port in use fails instead of sharing it (no SO_REUSEPORT).
TEST(RobotBridgeFlagsTest, AddressesAreCheckedAndAPortInUseIsAnError) {
  const auto run = [](const std::string& args) {
    const std::string command = std::string(DON_ROBOT_BRIDGE_PATH) + " " + args + " 2>&1";
    std::string output;
    FILE* pipe = popen(command.c_str(), "r");
    char buffer[512];
    while (pipe != nullptr && fgets(buffer, sizeof buffer, pipe) != nullptr) output += buffer;
    const int status = pipe != nullptr ? pclose(pipe) : -1;
    return std::make_pair(WIFEXITED(status) ? WEXITSTATUS(status) : -1, output);
  };
  for (const char* bad : {"--address=127.0.0.1:99999", "--address=127.0.0.1:+1",
                          "--address=127.0.0.1"}) {
    const auto [code, output] = run(bad);
    EXPECT_EQ(code, 2) << bad << ": " << output;
    EXPECT_NE(output.find("--address"), std::string::npos) << bad << ": " << output;
  }
  const auto [code, output] = run("--address=0.0.0.0:0");
  EXPECT_EQ(code, 2) << output;
  EXPECT_NE(output.find("--allow_insecure_remote=true"), std::string::npos) << output;
  EXPECT_EQ(run("--address=127.0.0.1:0 --allow_insecure_remote=maybe").first, 2);

  const fs::path dir = fs::temp_directory_path() / ("don_bridge_flags_" + std::to_string(getpid()));
  fs::create_directories(dir);
  ChildProcess first({DON_ROBOT_BRIDGE_PATH, "--address=127.0.0.1:0",
                      "--port_file=" + (dir / "port").string()},
                     dir / "first.log", dir / "port");
  const int port = first.port();
  ASSERT_GT(port, 0);
  const auto [second_code, second_output] =
      run("--address=127.0.0.1:" + std::to_string(port));
  EXPECT_EQ(second_code, 1) << second_output;
  EXPECT_NE(second_output.find("cannot listen"), std::string::npos) << second_output;
  EXPECT_EQ(first.Signal(SIGTERM), 0);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace don::server
