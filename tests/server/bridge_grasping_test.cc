// GraspPoint through a robot bridge: a real DonServer in this process started with
// --robot=bridge:127.0.0.1:PORT, the bridge a RobotBridgeServiceImpl over a simulated robot
// with a mug on its table (also in this process, on its own loopback port). A tiny model
// (trained on imported box scenes, as in grasping_server_test) is not meaningful, so the test
// pins the threshold to accept every view and checks that the pipeline's views, moves and the
// executed grasp went through the bridge: the bridge's camera is 160x120 while a local
// simulator would have been 640x480, and the bridged robot is the one that moved.

#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <functional>
#include <thread>

#include "core/scene/scene_log.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "proto/don/v1/grasping.grpc.pb.h"
#include "proto/don/v1/jobs.grpc.pb.h"
#include "proto/don/v1/robot.grpc.pb.h"
#include "proto/don/v1/training.grpc.pb.h"
#include "server/log.h"
#include "server/robot_backend.h"
#include "server/robot_bridge_service.h"
#include "server/server.h"
#include "tests/server/training_fixture.h"

namespace don::server {
namespace {
namespace fs = std::filesystem;
using std::chrono::milliseconds;

grpc::Status Call(const std::function<grpc::Status(grpc::ClientContext*)>& call) {
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(120));
  return call(&context);
}

TEST(BridgeGraspingTest, GraspPointMovesCapturesAndGraspsThroughTheBridge) {
  SetLoggingEnabled(false);
  const fs::path data_dir =
      fs::temp_directory_path() / ("don_bridge_grasping_test_" + std::to_string(getpid()));
  fs::remove_all(data_dir);
  const std::vector<std::string> scenes = testing::ImportProcessedScenes(data_dir, 2);
  ASSERT_EQ(scenes.size(), 2u);

  // The bridge: the simulator with a mug on the table, 160x120 camera.
  auto library = sim::ObjectLibrary::Create();
  ASSERT_TRUE(library.ok()) << library.status();
  SimRobotBackendOptions sim_options;
  sim_options.camera_scale = 0.25;
  sim_options.seed = 5;
  sim_options.objects = {"mug"};
  auto sim_robot = MakeSimRobot(sim_options, &*library);
  ASSERT_TRUE(sim_robot.ok()) << sim_robot.status();
  const geometry::RigidTransform initial_X_WE = (*sim_robot)->Status()->X_WE;
  RobotBridgeServiceImpl bridge(sim_robot->get(), "sim",
                                (*sim_robot)->world().workspace_centre_W());
  grpc::ServerBuilder builder;
  int bridge_port = 0;
  builder.AddListeningPort("127.0.0.1:0", grpc::InsecureServerCredentials(), &bridge_port);
  builder.RegisterService(&bridge);
  std::unique_ptr<grpc::Server> bridge_server = builder.BuildAndStart();
  ASSERT_GT(bridge_port, 0);

  ServerOptions options;
  options.address = "127.0.0.1:0";
  options.data_dir = data_dir;
  options.robot = "bridge:127.0.0.1:" + std::to_string(bridge_port);  // camera_scale stays 1
  auto server = DonServer::Start(options);
  ASSERT_TRUE(server.ok()) << server.status();
  grpc::ChannelArguments arguments;
  arguments.SetMaxReceiveMessageSize(64 << 20);
  auto channel = grpc::CreateCustomChannel("127.0.0.1:" + std::to_string((*server)->port()),
                                           grpc::InsecureChannelCredentials(), arguments);
  auto training = v1::TrainingService::NewStub(channel);
  auto jobs = v1::JobService::NewStub(channel);
  auto grasping = v1::GraspingService::NewStub(channel);

  // A tiny model.
  v1::Job job;
  ASSERT_TRUE(Call([&](auto* c) {
                return training->SubmitTraining(c, testing::TinyTraining(scenes, 4), &job);
              }).ok());
  for (int i = 0; i < 12000 && job.state() < v1::JOB_STATE_SUCCEEDED; ++i) {
    v1::GetJobRequest request;
    request.set_name(job.name());
    ASSERT_TRUE(Call([&](auto* c) { return jobs->GetJob(c, request, &job); }).ok());
    std::this_thread::sleep_for(milliseconds(10));
  }
  ASSERT_EQ(job.state(), v1::JOB_STATE_SUCCEEDED) << job.DebugString();

  auto log = scene::SceneLog::Open(data_dir / scenes[0]);
  ASSERT_TRUE(log.ok());
  v1::SetReferenceRequest set;
  set.set_request_id("bridge-ref");
  set.set_model(job.training().model());
  set.mutable_image()->set_frame(scenes[0] + "/frames/" +
                                 std::to_string(log->FrameIndices().front()));
  set.set_u(30);
  set.set_v(20);
  v1::Reference reference;
  grpc::Status status = Call([&](auto* c) { return grasping->SetReference(c, set, &reference); });
  ASSERT_TRUE(status.ok()) << status.error_message();

  v1::GraspPointRequest request;
  request.set_reference(reference.name());
  request.set_viewpoint_count(3);
  request.set_match_threshold(1e9);  // every view's best match counts
  request.set_execute(true);
  request.set_return_images(true);
  v1::GraspPointResponse response;
  status = Call([&](auto* c) { return grasping->GraspPoint(c, request, &response); });
  ASSERT_TRUE(status.ok()) << status.error_message();
  ASSERT_EQ(response.views_size(), 3);
  for (const v1::ViewMatch& view : response.views()) {
    EXPECT_EQ(view.rgb().width(), 160);  // the bridge's camera
    EXPECT_EQ(view.rgb().height(), 120);
  }
  EXPECT_FALSE((*sim_robot)->Status()->X_WE.isApprox(initial_X_WE, 1e-6));  // it moved
  const bool found = response.outcome() == v1::GraspPointResponse::OUTCOME_MATCH_FOUND;
  EXPECT_EQ(response.executed(), found) << response.detail();
  if (found) {
    // The outcome the bridged simulator reported for its grasp.
    EXPECT_TRUE(response.has_execution());
    if (response.execution().contact()) EXPECT_EQ(response.execution().object_name(), "mug");
  }

  // An e-stop on the bridge's side (its pendant) refuses the next GraspPoint's motion.
  (*sim_robot)->EStop();
  status = Call([&](auto* c) { return grasping->GraspPoint(c, request, &response); });
  EXPECT_EQ(status.error_code(), grpc::StatusCode::FAILED_PRECONDITION) << status.error_message();

  (*server)->Shutdown(milliseconds(100));
  server->reset();
  bridge_server->Shutdown(std::chrono::system_clock::now());
  fs::remove_all(data_dir);
}

}  // namespace
}  // namespace don::server
