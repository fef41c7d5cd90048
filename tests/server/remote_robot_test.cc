// RemoteRobot against a real RobotBridge gRPC server in this process (RobotBridgeServiceImpl
// over a SimRobot with a cylinder on the table), on a loopback port; plus ParseRobotBackend.

#include "server/remote_robot.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <thread>

#include "core/geometry/rigid_transform.h"
#include "core/sim_robot/sim_robot.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "server/log.h"
#include "server/robot_backend.h"
#include "server/robot_bridge_service.h"
#include "tests/common/test_meshes.h"

namespace don::server {
namespace {

using std::chrono::milliseconds;
using std::chrono::steady_clock;

double SecondsSince(steady_clock::time_point start) {
  return std::chrono::duration<double>(steady_clock::now() - start).count();
}

// Gripper pose: approach straight down (z_G = -z_W), fingers closing along y_W.
geometry::RigidTransform TopDownGrasp(const Eigen::Vector3d& p_WG) {
  geometry::RigidTransform X_WG = geometry::RigidTransform::Identity();
  X_WG.linear() << 1, 0, 0, 0, -1, 0, 0, 0, -1;
  X_WG.translation() = p_WG;
  return X_WG;
}

/// A bridge whose MoveCamera hangs for 3 s (a stuck driver) and whose Capture sends images of
/// the wrong size (a broken driver); everything else is the reference bridge.
class FaultyBridge : public RobotBridgeServiceImpl {
 public:
  using RobotBridgeServiceImpl::RobotBridgeServiceImpl;
  grpc::Status MoveCamera(grpc::ServerContext* context, const v1::BridgeMoveCameraRequest*,
                          v1::BridgeStatus*) override {
    for (int i = 0; i < 300 && !context->IsCancelled(); ++i) {
      std::this_thread::sleep_for(milliseconds(10));
    }
    return grpc::Status(grpc::StatusCode::ABORTED, "gave up");
  }
  grpc::Status Capture(grpc::ServerContext* context, const v1::BridgeCaptureRequest* request,
                       v1::BridgeCaptureResponse* response) override {
    grpc::Status status = RobotBridgeServiceImpl::Capture(context, request, response);
    response->mutable_rgb()->set_width(response->rgb().width() / 2);
    return status;
  }
};

class RemoteRobotTest : public ::testing::Test {
 protected:
  void SetUp() override {
    SetLoggingEnabled(false);
    auto world = sim::SimWorld::Create().value();
    geometry::RigidTransform X_WO = geometry::RigidTransform::Identity();
    X_WO.translation() = world->workspace_centre_W();
    object_W_ = X_WO.translation();
    ASSERT_TRUE(world->AddObject(don::testing::MakeCylinder(), X_WO).ok());
    ASSERT_TRUE(world->Commit().ok());
    robot::SimRobotOptions options;
    options.camera = geometry::PinholeCamera::Carmine().Scaled(0.25);
    sim_ = robot::SimRobot::Create(std::move(world), options).value();
  }
  void TearDown() override {
    if (server_) server_->Shutdown(std::chrono::system_clock::now());
  }

  /// Serves the simulator (or the faulty bridge) and connects a RemoteRobot to it.
  std::unique_ptr<RemoteRobot> Connect(bool faulty = false, RemoteRobotOptions options = {}) {
    if (faulty) {
      service_ = std::make_unique<FaultyBridge>(sim_.get(), "sim", object_W_);
    } else {
      service_ = std::make_unique<RobotBridgeServiceImpl>(sim_.get(), "sim", object_W_);
    }
    grpc::ServerBuilder builder;
    builder.AddListeningPort("127.0.0.1:0", grpc::InsecureServerCredentials(), &port_);
    builder.RegisterService(service_.get());
    server_ = builder.BuildAndStart();
    EXPECT_GT(port_, 0);
    address_ = "127.0.0.1:" + std::to_string(port_);
    options.address = address_;
    auto remote = RemoteRobot::Create(options);
    EXPECT_TRUE(remote.ok()) << remote.status();
    return remote.ok() ? std::move(*remote) : nullptr;
  }

  geometry::RigidTransform ViewOfTheObject() const {
    const Eigen::Vector3d top_W = object_W_ + Eigen::Vector3d(0, 0, 0.08);
    return geometry::LookAt(top_W + Eigen::Vector3d(-0.3, 0.0, 0.4), top_W);
  }

  Eigen::Vector3d object_W_;
  std::unique_ptr<robot::SimRobot> sim_;
  std::unique_ptr<RobotBridgeServiceImpl> service_;
  std::unique_ptr<grpc::Server> server_;
  int port_ = 0;
  std::string address_;
};

TEST_F(RemoteRobotTest, ReportsTheBridgedRobotsInfoAndStatus) {
  auto remote = Connect();
  ASSERT_NE(remote, nullptr);
  EXPECT_EQ(remote->robot_name(), "sim");
  EXPECT_EQ(remote->camera().width(), 160);
  EXPECT_EQ(remote->camera().height(), 120);
  EXPECT_DOUBLE_EQ(remote->camera().fx(), sim_->camera().fx());
  EXPECT_DOUBLE_EQ(remote->camera().cy(), sim_->camera().cy());
  EXPECT_TRUE(remote->workspace_centre_W().isApprox(object_W_));
  auto status = remote->Status();
  ASSERT_TRUE(status.ok()) << status.status();
  EXPECT_EQ(status->backend, "bridge:" + address_);
  EXPECT_FALSE(status->estopped);
  EXPECT_TRUE(status->X_EC.isApprox(sim_->Status()->X_EC, 1e-12));
  EXPECT_TRUE(status->X_WE.isApprox(sim_->Status()->X_WE, 1e-12));
}

TEST_F(RemoteRobotTest, MovesAndCapturesThroughTheBridge) {
  auto remote = Connect();
  ASSERT_NE(remote, nullptr);
  const geometry::RigidTransform X_WC = ViewOfTheObject();
  ASSERT_TRUE(remote->MoveCamera(X_WC).ok());
  EXPECT_TRUE((sim_->Status()->X_WE * sim_->Status()->X_EC).isApprox(X_WC, 1e-9));
  auto frame = remote->Capture();
  ASSERT_TRUE(frame.ok()) << frame.status();
  EXPECT_EQ(frame->rgb.type(), CV_8UC3);
  EXPECT_EQ(frame->depth_mm.type(), CV_16UC1);
  EXPECT_EQ(frame->rgb.size(), cv::Size(160, 120));
  EXPECT_EQ(frame->depth_mm.size(), cv::Size(160, 120));
  EXPECT_TRUE(frame->X_WC.isApprox(X_WC, 1e-9));
  EXPECT_GT(frame->timestamp_ns, 0);
  // The cylinder's top centre, seen where the simulator put it, at the depth it has.
  const Eigen::Vector3d top_C = X_WC.inverse() * (object_W_ + Eigen::Vector3d(0, 0, 0.08));
  const Eigen::Vector2d uv = remote->camera().Project(top_C);
  const int u = static_cast<int>(std::lround(uv.x())), v = static_cast<int>(std::lround(uv.y()));
  EXPECT_EQ(sim_->last_ground_truth().instance.at<uint16_t>(v, u), 1);
  EXPECT_NEAR(frame->depth_mm.at<uint16_t>(v, u), top_C.z() * 1000.0, 8.0);

  ASSERT_TRUE(remote->MoveEndEffector(sim_->Status()->X_WE).ok());
  const absl::Status far = remote->MoveEndEffector(geometry::RigidTransform(
      Eigen::Translation3d(5.0, 0.0, 0.5)));
  EXPECT_EQ(far.code(), absl::StatusCode::kInvalidArgument) << far;  // the robot's own answer
  EXPECT_EQ(far.message(),
            sim_->MoveEndEffector(geometry::RigidTransform(Eigen::Translation3d(5.0, 0.0, 0.5)))
                .message());
}

TEST_F(RemoteRobotTest, GraspOutcomeAndGripperComeBackFromTheSimulator) {
  auto remote = Connect();
  ASSERT_NE(remote, nullptr);
  ASSERT_TRUE(remote->SetGripper(true).ok());
  EXPECT_TRUE(remote->Status()->gripper_closed);
  ASSERT_TRUE(remote->SetGripper(false).ok());
  EXPECT_FALSE(remote->Status()->gripper_closed);
  auto outcome = remote->ExecuteGrasp(TopDownGrasp(object_W_ + Eigen::Vector3d(0, 0, 0.06)), 0.1, 0.0);
  ASSERT_TRUE(outcome.ok()) << outcome.status();
  EXPECT_TRUE(outcome->contact);
  EXPECT_TRUE(outcome->held) << outcome->detail;
  EXPECT_EQ(outcome->object_instance_id, 1);
  EXPECT_EQ(outcome->object_name, "test_cylinder");
  EXPECT_NEAR(outcome->width_m, 0.05, 0.003);
  // The contact patches' centre: the pads' centres, 1 cm above the fingertips at 6 cm.
  EXPECT_LT((outcome->contact_midpoint_W - (object_W_ + Eigen::Vector3d(0, 0, 0.07))).norm(),
            0.002);
  EXPECT_LT((outcome->contact_midpoint_O - Eigen::Vector3d(0, 0, 0.07)).norm(), 0.002);
  auto miss = remote->ExecuteGrasp(TopDownGrasp(object_W_ + Eigen::Vector3d(0.15, 0, 0.03)), 0.1, 0.0);
  ASSERT_TRUE(miss.ok()) << miss.status();
  EXPECT_FALSE(miss->held);
  EXPECT_FALSE(miss->detail.empty());
  EXPECT_EQ(remote->ExecuteGrasp(TopDownGrasp(object_W_), -1.0, 0.0).status().code(),
            absl::StatusCode::kInvalidArgument);
  // The pre-shape reaches the robot: opened only 4 cm, the fingers land on the 5 cm cylinder.
  auto narrow =
      remote->ExecuteGrasp(TopDownGrasp(object_W_ + Eigen::Vector3d(0, 0, 0.06)), 0.1, 0.04);
  ASSERT_TRUE(narrow.ok()) << narrow.status();
  EXPECT_FALSE(narrow->held);
  EXPECT_NE(narrow->detail.find("collision"), std::string::npos) << narrow->detail;
  EXPECT_EQ(remote->ExecuteGrasp(TopDownGrasp(object_W_), 0.1, NAN).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST_F(RemoteRobotTest, HandEyeExtrinsicsReachTheRobotAlsoWhileEStopped) {
  auto remote = Connect();
  ASSERT_NE(remote, nullptr);
  geometry::RigidTransform X_EC = sim_->Status()->X_EC;
  X_EC.translation() += Eigen::Vector3d(0.01, -0.02, 0.005);
  remote->EStop();
  ASSERT_TRUE(remote->SetHandEyeExtrinsics(X_EC).ok());
  EXPECT_TRUE(sim_->Status()->X_EC.isApprox(X_EC, 1e-12));
  EXPECT_TRUE(remote->Status()->X_EC.isApprox(X_EC, 1e-12));
  geometry::RigidTransform bad = X_EC;
  bad.linear() *= 2.0;  // not a rotation (a quaternion cannot carry it): refused before sending
  EXPECT_EQ(remote->SetHandEyeExtrinsics(bad).code(), absl::StatusCode::kInvalidArgument);
  // The robot's own refusal comes back with its code and message.
  geometry::RigidTransform far = X_EC;
  far.translation() = Eigen::Vector3d(2.0, 0, 0);
  const absl::Status refused = remote->SetHandEyeExtrinsics(far);
  EXPECT_EQ(refused.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(refused.message().find("from the flange"), std::string::npos) << refused;
  EXPECT_TRUE(sim_->Status()->X_EC.isApprox(X_EC, 1e-12));
}

TEST_F(RemoteRobotTest, EStopLatchesOnBothSidesUntilReset) {
  auto remote = Connect();
  ASSERT_NE(remote, nullptr);
  ASSERT_TRUE(remote->SetGripper(true).ok());
  remote->EStop();
  EXPECT_TRUE(sim_->Status()->estopped);  // delivered to the bridged robot
  EXPECT_TRUE(remote->Status()->estopped);
  EXPECT_EQ(remote->MoveCamera(ViewOfTheObject()).code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(remote->Capture().status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(remote->SetGripper(false).code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(remote->ExecuteGrasp(TopDownGrasp(object_W_), 0.1, 0.0).status().code(),
            absl::StatusCode::kFailedPrecondition);
  ASSERT_TRUE(remote->Reset().ok());
  EXPECT_FALSE(sim_->Status()->estopped);
  auto status = remote->Status();
  EXPECT_FALSE(status->estopped);
  EXPECT_FALSE(status->gripper_closed);  // Reset reopens the gripper
  EXPECT_TRUE(remote->MoveCamera(ViewOfTheObject()).ok());
  // The bridge's own latch (e.g. the pendant's stop button) also stops the server's calls.
  sim_->EStop();
  EXPECT_TRUE(remote->Status()->estopped);
  EXPECT_EQ(remote->MoveCamera(ViewOfTheObject()).code(), absl::StatusCode::kFailedPrecondition);
  ASSERT_TRUE(remote->Reset().ok());
}

TEST_F(RemoteRobotTest, ABridgeThatIsDownIsUnavailableAndEStopStillLatchesLocally) {
  auto remote = Connect();
  ASSERT_NE(remote, nullptr);
  server_->Shutdown(std::chrono::system_clock::now());
  server_.reset();

  auto start = steady_clock::now();
  auto status = remote->Status();
  EXPECT_LT(SecondsSince(start), 2.0);
  EXPECT_EQ(status.status().code(), absl::StatusCode::kUnavailable);
  EXPECT_NE(status.status().message().find("robot bridge at " + address_), std::string::npos)
      << status.status();
  start = steady_clock::now();
  remote->EStop();  // best effort: the bridge cannot be told, but the server latches
  EXPECT_LT(SecondsSince(start), 1.0);
  for (const absl::Status& refused :
       {remote->MoveCamera(ViewOfTheObject()), remote->Capture().status(),
        remote->SetGripper(true)}) {
    EXPECT_EQ(refused.code(), absl::StatusCode::kFailedPrecondition) << refused;
  }
  // Reset cannot reach the robot either, so the latch stays.
  const absl::Status reset = remote->Reset();
  EXPECT_EQ(reset.code(), absl::StatusCode::kUnavailable) << reset;
  EXPECT_EQ(remote->MoveCamera(ViewOfTheObject()).code(), absl::StatusCode::kFailedPrecondition);
}

TEST_F(RemoteRobotTest, NoBridgeAtTheAddressFailsToConnectWithUnavailable) {
  // A port that was just free: bind one, note it, close it.
  const int socket_fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in address{};
  address.sin_family = AF_INET;
  address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  ASSERT_EQ(bind(socket_fd, reinterpret_cast<sockaddr*>(&address), sizeof(address)), 0);
  socklen_t length = sizeof(address);
  ASSERT_EQ(getsockname(socket_fd, reinterpret_cast<sockaddr*>(&address), &length), 0);
  const int port = ntohs(address.sin_port);
  close(socket_fd);
  RemoteRobotOptions options;
  options.address = "127.0.0.1:" + std::to_string(port);
  options.connect_timeout = milliseconds(300);
  const auto start = steady_clock::now();
  auto remote = RemoteRobot::Create(options);
  EXPECT_LT(SecondsSince(start), 2.0);
  EXPECT_EQ(remote.status().code(), absl::StatusCode::kUnavailable);
  EXPECT_NE(remote.status().message().find(options.address), std::string::npos)
      << remote.status();

  options.address = "";
  EXPECT_EQ(RemoteRobot::Create(options).status().code(), absl::StatusCode::kInvalidArgument);
  options.address = "127.0.0.1:1";
  options.estop_timeout = milliseconds(0);
  EXPECT_EQ(RemoteRobot::Create(options).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST_F(RemoteRobotTest, AStuckBridgeHitsTheDeadlineAndEStopDoesNotWaitForIt) {
  RemoteRobotOptions options;
  options.motion_timeout = milliseconds(300);
  auto remote = Connect(/*faulty=*/true, options);
  ASSERT_NE(remote, nullptr);
  // A move that never finishes, with an e-stop arriving while it hangs.
  std::thread stopper([&] {
    std::this_thread::sleep_for(milliseconds(100));
    const auto start = steady_clock::now();
    remote->EStop();
    EXPECT_LT(SecondsSince(start), 0.5);
  });
  const auto start = steady_clock::now();
  const absl::Status moved = remote->MoveCamera(ViewOfTheObject());
  stopper.join();
  EXPECT_LT(SecondsSince(start), 1.5);
  EXPECT_EQ(moved.code(), absl::StatusCode::kDeadlineExceeded) << moved;
  EXPECT_NE(moved.message().find(address_), std::string::npos) << moved;
  EXPECT_NE(moved.message().find("MoveCamera"), std::string::npos) << moved;
  EXPECT_TRUE(sim_->Status()->estopped);
  ASSERT_TRUE(remote->Reset().ok());
  // A capture whose RGB image does not match the camera: INTERNAL naming the field.
  const auto frame = remote->Capture();
  EXPECT_EQ(frame.status().code(), absl::StatusCode::kInternal) << frame.status();
  EXPECT_NE(frame.status().message().find("rgb"), std::string::npos) << frame.status();
}

TEST(ParseRobotBackendTest, AcceptsSimAndBridgeAddressesAndNamesBadValues) {
  auto sim = ParseRobotBackend("sim");
  ASSERT_TRUE(sim.ok());
  EXPECT_EQ(sim->kind, RobotBackendSpec::Kind::kSim);
  auto bridge = ParseRobotBackend("bridge:robot-pc.lab:50061");
  ASSERT_TRUE(bridge.ok()) << bridge.status();
  EXPECT_EQ(bridge->kind, RobotBackendSpec::Kind::kBridge);
  EXPECT_EQ(bridge->bridge_address, "robot-pc.lab:50061");
  EXPECT_EQ(ParseRobotBackend("bridge:[::1]:7")->bridge_address, "[::1]:7");
  for (const char* bad : {"", "real", "bridge:", "bridge:host", "bridge::50061",
                          "bridge:host:0", "bridge:host:70000", "bridge:host:port",
                          "bridge:host:+1", "bridge:host: 1", "bridge:host:1 ",
                          "bridge:host:123456"}) {
    auto parsed = ParseRobotBackend(bad);
    EXPECT_EQ(parsed.status().code(), absl::StatusCode::kInvalidArgument) << bad;
    EXPECT_NE(parsed.status().message().find("--robot="), std::string::npos) << bad;
  }
}

}  // namespace
}  // namespace don::server
