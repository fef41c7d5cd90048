// Integration tests: a real DonServer in this process on a free loopback port, called through
// the generated C++ clients over TCP.

#include "server/server.h"

#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <functional>
#include <thread>

#include "core/geometry/rigid_transform.h"
#include "core/scene/scene_log.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "proto/don/v1/jobs.grpc.pb.h"
#include "proto/don/v1/robot.grpc.pb.h"
#include "proto/don/v1/scenes.grpc.pb.h"
#include "server/log.h"
#include "server/proto_convert.h"

namespace don::server {
namespace {
namespace fs = std::filesystem;
using std::chrono::milliseconds;

class ServerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    SetLoggingEnabled(false);
    data_dir_ = fs::temp_directory_path() /
                ("don_server_test_" + std::to_string(getpid()) + "_" +
                 ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(data_dir_);
    StartServer();
  }
  void TearDown() override {
    if (server_) server_->Shutdown(milliseconds(100));
    server_.reset();
    fs::remove_all(data_dir_);
  }

  void StartServer() {
    ServerOptions options;
    options.address = "127.0.0.1:0";
    options.data_dir = data_dir_;
    options.camera_scale = 0.25;  // 160x120: keeps collection fast
    auto server = DonServer::Start(options);
    ASSERT_TRUE(server.ok()) << server.status();
    server_ = std::move(*server);
    grpc::ChannelArguments arguments;
    arguments.SetMaxReceiveMessageSize(64 << 20);
    auto channel = grpc::CreateCustomChannel("127.0.0.1:" + std::to_string(server_->port()),
                                             grpc::InsecureChannelCredentials(), arguments);
    robot_ = v1::RobotService::NewStub(channel);
    scenes_ = v1::SceneService::NewStub(channel);
    jobs_ = v1::JobService::NewStub(channel);
  }

  void StopServer() {
    server_->Shutdown(milliseconds(500));
    server_.reset();
  }

  // Small collection request: the mug, 1 s scans (~10 kept frames).
  static v1::CollectScenesRequest TinyCollect(int scenes, double duration_s = 1.0) {
    v1::CollectScenesRequest request;
    request.add_objects("mug");
    request.set_scene_count(scenes);
    request.set_scan_duration_s(duration_s);
    request.set_seed(3);
    return request;
  }

  v1::Job Collect(const v1::CollectScenesRequest& request) {
    grpc::ClientContext context;
    v1::Job job;
    const grpc::Status status = scenes_->CollectScenes(&context, request, &job);
    EXPECT_TRUE(status.ok()) << status.error_message();
    return job;
  }

  v1::Job GetJob(const std::string& name, grpc::Status* status_out = nullptr) {
    grpc::ClientContext context;
    v1::GetJobRequest request;
    request.set_name(name);
    v1::Job job;
    const grpc::Status status = jobs_->GetJob(&context, request, &job);
    if (status_out) *status_out = status;
    return job;
  }

  // Polls until `done(job)` or ~20 s pass.
  v1::Job WaitFor(const std::string& name, const std::function<bool(const v1::Job&)>& done) {
    v1::Job job;
    for (int i = 0; i < 2000; ++i) {
      job = GetJob(name);
      if (done(job)) return job;
      std::this_thread::sleep_for(milliseconds(10));
    }
    ADD_FAILURE() << "timed out waiting on " << name << ": " << job.DebugString();
    return job;
  }
  static bool Terminal(const v1::Job& job) { return job.state() >= v1::JOB_STATE_SUCCEEDED; }
  static bool RunningWithProgress(const v1::Job& job) {
    return job.state() == v1::JOB_STATE_RUNNING && job.progress().fraction() > 0;
  }

  v1::RobotStatus Status() {
    grpc::ClientContext context;
    v1::RobotStatus status;
    EXPECT_TRUE(robot_->GetStatus(&context, {}, &status).ok());
    return status;
  }

  grpc::Status MoveCamera(const geometry::RigidTransform& X_WC) {
    grpc::ClientContext context;
    v1::MoveCameraRequest request;
    PoseToProto(X_WC, request.mutable_x_wc());
    v1::RobotStatus response;
    return robot_->MoveCamera(&context, request, &response);
  }

  grpc::Status Capture(v1::CaptureResponse* response) {
    grpc::ClientContext context;
    return robot_->Capture(&context, {}, response);
  }

  grpc::Status Simple(const std::function<grpc::Status(grpc::ClientContext*)>& call) {
    grpc::ClientContext context;
    return call(&context);
  }

  // A camera pose above the table centre, looking at it.
  static geometry::RigidTransform LookingAtTable() {
    const Eigen::Vector3d target(0.6, 0.0, 0.0);
    return geometry::LookAt(target + Eigen::Vector3d(-0.3, 0.0, 0.5), target);
  }

  fs::path data_dir_;
  std::unique_ptr<DonServer> server_;
  std::unique_ptr<v1::RobotService::Stub> robot_;
  std::unique_ptr<v1::SceneService::Stub> scenes_;
  std::unique_ptr<v1::JobService::Stub> jobs_;
};

TEST_F(ServerTest, RobotStatusDescribesTheSimulatedRobot) {
  const v1::RobotStatus status = Status();
  EXPECT_EQ(status.backend(), "sim");
  EXPECT_FALSE(status.estopped());
  EXPECT_EQ(status.busy_with(), "");
  EXPECT_EQ(status.camera().width(), 160);
  EXPECT_EQ(status.camera().height(), 120);
  EXPECT_NEAR(status.x_we().rotation().w() * status.x_we().rotation().w() +
                  status.x_we().rotation().x() * status.x_we().rotation().x() +
                  status.x_we().rotation().y() * status.x_we().rotation().y() +
                  status.x_we().rotation().z() * status.x_we().rotation().z(),
              1.0, 1e-9);
}

TEST_F(ServerTest, MoveCameraThenCaptureReturnsImagesAtThatPose) {
  const geometry::RigidTransform X_WC = LookingAtTable();
  ASSERT_TRUE(MoveCamera(X_WC).ok());
  v1::CaptureResponse frame;
  const grpc::Status status = Capture(&frame);
  ASSERT_TRUE(status.ok()) << status.error_message();
  EXPECT_EQ(frame.rgb().encoding(), v1::Image::ENCODING_RGB8);
  EXPECT_EQ(frame.rgb().width(), 160);
  EXPECT_EQ(frame.rgb().height(), 120);
  EXPECT_EQ(frame.rgb().data().size(), 160u * 120u * 3u);
  EXPECT_EQ(frame.depth().encoding(), v1::Image::ENCODING_DEPTH16_MM);
  ASSERT_EQ(frame.depth().data().size(), 160u * 120u * 2u);
  // The image centre sees the table about 0.58 m away along the optical axis.
  const auto* depth = reinterpret_cast<const uint16_t*>(frame.depth().data().data());
  const uint16_t centre_mm = depth[60 * 160 + 80];
  EXPECT_NEAR(centre_mm, 583.0, 25.0);
  auto X_WC_reported = PoseFromProto(&frame.x_wc(), "X_WC");
  ASSERT_TRUE(X_WC_reported.ok());
  EXPECT_TRUE(X_WC_reported->isApprox(X_WC, 1e-9));
  EXPECT_GT(frame.timestamp_ns(), 0);

  // MoveEndEffector reports the pose back in the status.
  geometry::RigidTransform X_WE = geometry::RigidTransform::Identity();
  X_WE.translation() = Eigen::Vector3d(0.4, 0.1, 0.5);
  v1::MoveEndEffectorRequest move;
  PoseToProto(X_WE, move.mutable_x_we());
  v1::RobotStatus after;
  ASSERT_TRUE(Simple([&](auto* c) { return robot_->MoveEndEffector(c, move, &after); }).ok());
  EXPECT_NEAR(after.x_we().translation_m().x(), 0.4, 1e-12);
  EXPECT_NEAR(after.x_we().translation_m().z(), 0.5, 1e-12);
}

TEST_F(ServerTest, BadPosesAreInvalidArgumentsNamingTheField) {
  v1::MoveEndEffectorRequest missing;
  v1::RobotStatus response;
  grpc::Status status =
      Simple([&](auto* c) { return robot_->MoveEndEffector(c, missing, &response); });
  EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(status.error_message(), "X_WE is required");

  v1::MoveEndEffectorRequest zero;
  zero.mutable_x_we()->mutable_rotation();  // all zeros
  status = Simple([&](auto* c) { return robot_->MoveEndEffector(c, zero, &response); });
  EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(status.error_message().find("X_WE.rotation"), std::string::npos)
      << status.error_message();

  v1::MoveCameraRequest far;
  geometry::RigidTransform X_WC = LookingAtTable();
  X_WC.translation() = Eigen::Vector3d(5.0, 0.0, 1.0);  // beyond reach
  PoseToProto(X_WC, far.mutable_x_wc());
  status = Simple([&](auto* c) { return robot_->MoveCamera(c, far, &response); });
  EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(status.error_message().rfind("X_WC: ", 0), 0u) << status.error_message();
  EXPECT_NE(status.error_message().find("reach"), std::string::npos) << status.error_message();
}

TEST_F(ServerTest, EStopLatchesUntilReset) {
  v1::RobotStatus response;
  ASSERT_TRUE(Simple([&](auto* c) { return robot_->EStop(c, {}, &response); }).ok());
  EXPECT_TRUE(response.estopped());
  EXPECT_TRUE(Status().estopped());
  grpc::Status status = MoveCamera(LookingAtTable());
  EXPECT_EQ(status.error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  EXPECT_NE(status.error_message().find("e-stopped"), std::string::npos);
  v1::CaptureResponse frame;
  EXPECT_EQ(Capture(&frame).error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  v1::SetGripperRequest close;
  close.set_closed(true);
  EXPECT_EQ(Simple([&](auto* c) { return robot_->SetGripper(c, close, &response); }).error_code(),
            grpc::StatusCode::FAILED_PRECONDITION);
  // EStop again is fine (latched, idempotent).
  EXPECT_TRUE(Simple([&](auto* c) { return robot_->EStop(c, {}, &response); }).ok());
  ASSERT_TRUE(Simple([&](auto* c) { return robot_->Reset(c, {}, &response); }).ok());
  EXPECT_FALSE(response.estopped());
  EXPECT_TRUE(MoveCamera(LookingAtTable()).ok());
  ASSERT_TRUE(Simple([&](auto* c) { return robot_->SetGripper(c, close, &response); }).ok());
  EXPECT_TRUE(response.gripper_closed());
  v1::SetGripperRequest open;
  ASSERT_TRUE(Simple([&](auto* c) { return robot_->SetGripper(c, open, &response); }).ok());
  EXPECT_FALSE(response.gripper_closed());
}

TEST_F(ServerTest, CollectScenesWritesDonScenesAndWatchStreamsProgress) {
  const v1::Job job = Collect(TinyCollect(2));
  EXPECT_EQ(job.type(), v1::JOB_TYPE_COLLECT_SCENES);
  EXPECT_EQ(job.name().rfind("jobs/", 0), 0u);

  grpc::ClientContext watch_context;
  v1::WatchJobRequest watch;
  watch.set_name(job.name());
  auto reader = jobs_->WatchJob(&watch_context, watch);
  v1::Job update;
  int updates = 0, with_frames = 0;
  v1::Job last;
  while (reader->Read(&update)) {
    ++updates;
    if (update.progress().message().find("frame") != std::string::npos) ++with_frames;
    last = update;
  }
  ASSERT_TRUE(reader->Finish().ok());
  EXPECT_GT(with_frames, 2);
  ASSERT_EQ(last.state(), v1::JOB_STATE_SUCCEEDED) << last.DebugString();
  EXPECT_DOUBLE_EQ(last.progress().fraction(), 1.0);
  ASSERT_EQ(last.collect_scenes().scenes_size(), 2);

  grpc::ClientContext list_context;
  v1::ListScenesResponse listed;
  ASSERT_TRUE(scenes_->ListScenes(&list_context, {}, &listed).ok());
  ASSERT_EQ(listed.scenes_size(), 2);
  EXPECT_EQ(listed.scenes(0).name(), last.collect_scenes().scenes(1));  // newest first

  const std::string name = last.collect_scenes().scenes(0);
  v1::GetSceneRequest get;
  get.set_name(name);
  v1::Scene scene;
  ASSERT_TRUE(Simple([&](auto* c) { return scenes_->GetScene(c, get, &scene); }).ok());
  EXPECT_GT(scene.frame_count(), 2);
  EXPECT_EQ(scene.camera().width(), 160);
  EXPECT_EQ(scene.job(), job.name());
  ASSERT_EQ(scene.objects_size(), 1);
  EXPECT_EQ(scene.objects(0), "mug");
  EXPECT_FALSE(scene.has_masks());

  // On disk: a DON scene log, with ground truth beside processed/.
  const fs::path dir = data_dir_ / "scenes" / name.substr(std::string("scenes/").size());
  auto log = scene::SceneLog::Open(dir);
  ASSERT_TRUE(log.ok()) << log.status();
  EXPECT_EQ(static_cast<int>(log->frames().size()), scene.frame_count());
  EXPECT_TRUE(log->HasImages(log->FrameIndices().front()));
  EXPECT_TRUE(fs::exists(dir / "ground_truth" / "world.yaml"));
  EXPECT_TRUE(fs::exists(dir / "contact_sheet.png"));
  for (const auto& entry : fs::directory_iterator(data_dir_ / "scenes")) {
    EXPECT_EQ(entry.path().filename().string().rfind(".staging", 0), std::string::npos);
  }

  v1::DeleteSceneRequest remove;
  remove.set_name(name);
  v1::DeleteSceneResponse removed;
  ASSERT_TRUE(Simple([&](auto* c) { return scenes_->DeleteScene(c, remove, &removed); }).ok());
  EXPECT_FALSE(fs::exists(dir));
  EXPECT_EQ(Simple([&](auto* c) { return scenes_->GetScene(c, get, &scene); }).error_code(),
            grpc::StatusCode::NOT_FOUND);
  EXPECT_EQ(Simple([&](auto* c) { return scenes_->DeleteScene(c, remove, &removed); }).error_code(),
            grpc::StatusCode::NOT_FOUND);
}

TEST_F(ServerTest, SameRequestIdReturnsTheSameJob) {
  v1::CollectScenesRequest request = TinyCollect(1);
  request.set_request_id("7d7e4f0c-retry-me");
  const v1::Job first = Collect(request);
  const v1::Job second = Collect(request);
  EXPECT_EQ(first.name(), second.name());
  EXPECT_EQ(second.request_id(), "7d7e4f0c-retry-me");
  // The same request_id for a different request is refused.
  v1::CollectScenesRequest other = request;
  other.set_scene_count(2);
  v1::Job job;
  const grpc::Status status =
      Simple([&](auto* c) { return scenes_->CollectScenes(c, other, &job); });
  EXPECT_EQ(status.error_code(), grpc::StatusCode::ALREADY_EXISTS);
  EXPECT_NE(status.error_message().find("request_id"), std::string::npos);
  WaitFor(first.name(), Terminal);
  grpc::ClientContext context;
  v1::ListJobsResponse jobs;
  ASSERT_TRUE(jobs_->ListJobs(&context, {}, &jobs).ok());
  EXPECT_EQ(jobs.jobs_size(), 1);
  // After the job finished, a retry still returns it (and starts nothing).
  EXPECT_EQ(Collect(request).name(), first.name());
}

TEST_F(ServerTest, CollectScenesValidatesItsRequest) {
  v1::Job job;
  v1::CollectScenesRequest unknown = TinyCollect(1);
  unknown.add_objects("no_such_object");
  grpc::Status status = Simple([&](auto* c) { return scenes_->CollectScenes(c, unknown, &job); });
  EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(status.error_message().find("objects[1]"), std::string::npos) << status.error_message();
  v1::CollectScenesRequest none;
  status = Simple([&](auto* c) { return scenes_->CollectScenes(c, none, &job); });
  EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(status.error_message().find("objects"), std::string::npos);
  v1::CollectScenesRequest many = TinyCollect(1000);
  status = Simple([&](auto* c) { return scenes_->CollectScenes(c, many, &job); });
  EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(status.error_message().find("scene_count"), std::string::npos);
  v1::CollectScenesRequest bent = TinyCollect(1);
  bent.set_deformation(2.0);
  status = Simple([&](auto* c) { return scenes_->CollectScenes(c, bent, &job); });
  EXPECT_NE(status.error_message().find("deformation"), std::string::npos);
}

TEST_F(ServerTest, UnknownAndMalformedNames) {
  grpc::Status status;
  GetJob("jobs/0123456789abcdef", &status);
  EXPECT_EQ(status.error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_NE(status.error_message().find("jobs/0123456789abcdef"), std::string::npos);
  for (const char* bad : {"", "jobs/", "jobs/../../etc/passwd", "scenes/abc", "jobs/ABC"}) {
    GetJob(bad, &status);
    EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << bad;
    EXPECT_NE(status.error_message().find("name"), std::string::npos) << status.error_message();
  }
  v1::CancelJobRequest cancel;
  cancel.set_name("jobs/feedfeedfeedfeed");
  v1::Job job;
  EXPECT_EQ(Simple([&](auto* c) { return jobs_->CancelJob(c, cancel, &job); }).error_code(),
            grpc::StatusCode::NOT_FOUND);
  v1::GetSceneRequest get;
  get.set_name("scenes/nothing-here");
  v1::Scene scene;
  EXPECT_EQ(Simple([&](auto* c) { return scenes_->GetScene(c, get, &scene); }).error_code(),
            grpc::StatusCode::NOT_FOUND);
  get.set_name("scenes/../../../tmp");
  EXPECT_EQ(Simple([&](auto* c) { return scenes_->GetScene(c, get, &scene); }).error_code(),
            grpc::StatusCode::INVALID_ARGUMENT);
  v1::DeleteSceneRequest remove;
  remove.set_name("scenes/..");
  v1::DeleteSceneResponse removed;
  EXPECT_EQ(Simple([&](auto* c) { return scenes_->DeleteScene(c, remove, &removed); }).error_code(),
            grpc::StatusCode::INVALID_ARGUMENT);
  grpc::ClientContext watch_context;
  v1::WatchJobRequest watch;
  watch.set_name("jobs/0000000000000000");
  auto reader = jobs_->WatchJob(&watch_context, watch);
  EXPECT_FALSE(reader->Read(&job));
  EXPECT_EQ(reader->Finish().error_code(), grpc::StatusCode::NOT_FOUND);
}

TEST_F(ServerTest, BusyRobotAbortsInteractiveCallsButEStopStopsTheJob) {
  const v1::Job job = Collect(TinyCollect(1, /*duration_s=*/600));
  WaitFor(job.name(), RunningWithProgress);
  EXPECT_EQ(Status().busy_with(), job.name());
  grpc::Status status = MoveCamera(LookingAtTable());
  EXPECT_EQ(status.error_code(), grpc::StatusCode::ABORTED);
  EXPECT_NE(status.error_message().find(job.name()), std::string::npos) << status.error_message();
  v1::CaptureResponse frame;
  EXPECT_EQ(Capture(&frame).error_code(), grpc::StatusCode::ABORTED);
  v1::RobotStatus response;
  EXPECT_EQ(Simple([&](auto* c) { return robot_->Reset(c, {}, &response); }).error_code(),
            grpc::StatusCode::ABORTED);

  const auto start = std::chrono::steady_clock::now();
  ASSERT_TRUE(Simple([&](auto* c) { return robot_->EStop(c, {}, &response); }).ok());
  EXPECT_TRUE(response.estopped());
  EXPECT_LT(std::chrono::steady_clock::now() - start, milliseconds(500));
  const v1::Job ended = WaitFor(job.name(), Terminal);
  EXPECT_EQ(ended.state(), v1::JOB_STATE_FAILED);
  EXPECT_EQ(ended.error().code(), static_cast<int>(grpc::StatusCode::FAILED_PRECONDITION));
  EXPECT_NE(ended.error().message().find("e-stopped"), std::string::npos);
  EXPECT_EQ(ended.collect_scenes().scenes_size(), 0);
  // The robot is free again; still latched until Reset.
  EXPECT_EQ(MoveCamera(LookingAtTable()).error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  ASSERT_TRUE(Simple([&](auto* c) { return robot_->Reset(c, {}, &response); }).ok());
  EXPECT_TRUE(MoveCamera(LookingAtTable()).ok());
}

TEST_F(ServerTest, CancelQueuedAndRunningJobs) {
  const v1::Job running = Collect(TinyCollect(1, 600));
  const v1::Job queued = Collect(TinyCollect(2, 600));
  WaitFor(running.name(), RunningWithProgress);
  EXPECT_EQ(GetJob(queued.name()).state(), v1::JOB_STATE_QUEUED);

  v1::CancelJobRequest cancel;
  cancel.set_name(queued.name());
  v1::Job job;
  ASSERT_TRUE(Simple([&](auto* c) { return jobs_->CancelJob(c, cancel, &job); }).ok());
  EXPECT_EQ(job.state(), v1::JOB_STATE_CANCELLED);

  cancel.set_name(running.name());
  ASSERT_TRUE(Simple([&](auto* c) { return jobs_->CancelJob(c, cancel, &job); }).ok());
  const v1::Job ended = WaitFor(running.name(), Terminal);
  EXPECT_EQ(ended.state(), v1::JOB_STATE_CANCELLED);
  EXPECT_EQ(ended.error().code(), static_cast<int>(grpc::StatusCode::CANCELLED));
  // Cancelling again returns the cancelled job; nothing of the half scan is left.
  ASSERT_TRUE(Simple([&](auto* c) { return jobs_->CancelJob(c, cancel, &job); }).ok());
  EXPECT_EQ(job.state(), v1::JOB_STATE_CANCELLED);
  grpc::ClientContext list_context;
  v1::ListScenesResponse listed;
  ASSERT_TRUE(scenes_->ListScenes(&list_context, {}, &listed).ok());
  EXPECT_EQ(listed.scenes_size(), 0);
  EXPECT_EQ(std::distance(fs::directory_iterator(data_dir_ / "scenes"), fs::directory_iterator()),
            0);
  EXPECT_EQ(Status().busy_with(), "");

  // A finished job cannot be cancelled.
  const v1::Job quick = Collect(TinyCollect(1));
  WaitFor(quick.name(), Terminal);
  cancel.set_name(quick.name());
  const grpc::Status status = Simple([&](auto* c) { return jobs_->CancelJob(c, cancel, &job); });
  EXPECT_EQ(status.error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  EXPECT_NE(status.error_message().find("SUCCEEDED"), std::string::npos);
}

TEST_F(ServerTest, ListJobsPagesAndFilters) {
  std::vector<std::string> names;
  for (int i = 0; i < 3; ++i) {
    names.push_back(Collect(TinyCollect(1, 600)).name());
    v1::CancelJobRequest cancel;
    cancel.set_name(names.back());
    v1::Job job;
    ASSERT_TRUE(Simple([&](auto* c) { return jobs_->CancelJob(c, cancel, &job); }).ok());
    WaitFor(names.back(), Terminal);
  }
  v1::ListJobsRequest request;
  request.set_page_size(2);
  v1::ListJobsResponse page;
  ASSERT_TRUE(Simple([&](auto* c) { return jobs_->ListJobs(c, request, &page); }).ok());
  ASSERT_EQ(page.jobs_size(), 2);
  EXPECT_EQ(page.jobs(0).name(), names[2]);
  EXPECT_EQ(page.jobs(1).name(), names[1]);
  ASSERT_FALSE(page.next_page_token().empty());
  request.set_page_token(page.next_page_token());
  v1::ListJobsResponse rest;
  ASSERT_TRUE(Simple([&](auto* c) { return jobs_->ListJobs(c, request, &rest); }).ok());
  ASSERT_EQ(rest.jobs_size(), 1);
  EXPECT_EQ(rest.jobs(0).name(), names[0]);
  EXPECT_TRUE(rest.next_page_token().empty());

  v1::ListJobsRequest succeeded;
  succeeded.set_state(v1::JOB_STATE_SUCCEEDED);
  v1::ListJobsResponse none;
  ASSERT_TRUE(Simple([&](auto* c) { return jobs_->ListJobs(c, succeeded, &none); }).ok());
  EXPECT_EQ(none.jobs_size(), 0);

  v1::ListJobsRequest bad;
  bad.set_page_token("not-a-token");
  grpc::Status status = Simple([&](auto* c) { return jobs_->ListJobs(c, bad, &none); });
  EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(status.error_message().find("page_token"), std::string::npos);
  v1::ListScenesRequest negative;
  negative.set_page_size(-1);
  v1::ListScenesResponse scenes;
  status = Simple([&](auto* c) { return scenes_->ListScenes(c, negative, &scenes); });
  EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(status.error_message().find("page_size"), std::string::npos);
}

TEST_F(ServerTest, RestartKeepsJobsAndScenesAndInterruptsTheRunningJob) {
  const v1::Job done = Collect(TinyCollect(1));
  const v1::Job finished = WaitFor(done.name(), Terminal);
  ASSERT_EQ(finished.state(), v1::JOB_STATE_SUCCEEDED);
  const v1::Job running = Collect(TinyCollect(1, 600));
  WaitFor(running.name(), RunningWithProgress);

  // A second server cannot take the same data directory.
  ServerOptions options;
  options.address = "127.0.0.1:0";
  options.data_dir = data_dir_;
  EXPECT_EQ(DonServer::Start(options).status().code(), absl::StatusCode::kFailedPrecondition);

  StopServer();
  StartServer();
  const v1::Job interrupted = GetJob(running.name());
  EXPECT_EQ(interrupted.state(), v1::JOB_STATE_INTERRUPTED);
  EXPECT_FALSE(interrupted.error().message().empty());
  const v1::Job kept = GetJob(done.name());
  EXPECT_EQ(kept.state(), v1::JOB_STATE_SUCCEEDED);
  ASSERT_EQ(kept.collect_scenes().scenes_size(), 1);
  v1::GetSceneRequest get;
  get.set_name(kept.collect_scenes().scenes(0));
  v1::Scene scene;
  ASSERT_TRUE(Simple([&](auto* c) { return scenes_->GetScene(c, get, &scene); }).ok());
  EXPECT_GT(scene.frame_count(), 2);
  grpc::ClientContext list_context;
  v1::ListScenesResponse listed;
  ASSERT_TRUE(scenes_->ListScenes(&list_context, {}, &listed).ok());
  EXPECT_EQ(listed.scenes_size(), 1);  // the interrupted scan left nothing
  EXPECT_EQ(Status().busy_with(), "");
}

}  // namespace
}  // namespace don::server
