// Integration tests of GraspingService and of SceneService's ImportScene and ProcessScene: a real
// DonServer in this process on a loopback port, called through the generated C++ clients.
//
// One server for the suite (training a model and placing an object cost seconds): processed box
// scenes imported before it starts, a tiny model trained on them (ResNet-18, 64x48, 4 steps),
// and a short CollectScenes job so that the simulated table holds an object for GraspPoint.
// The tiny model's matches are not meaningful, so GraspPoint tests pin the threshold to accept
// every view (or none) and check what the pipeline reports, not where it grasps.

#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <functional>
#include <limits>
#include <map>
#include <thread>

#include "Eigen/Core"
#include "absl/strings/match.h"
#include "core/grasp/descriptor_matcher.h"
#include "core/sim_robot/sim_trial.h"
#include "core/grasp/viewpoint_ring.h"
#include "core/model/descriptor_model.h"
#include "core/model/model_folder.h"
#include "core/model/reference_views.h"
#include "core/scene/scene_log.h"
#include "core/sim/ground_truth.h"
#include "core/sim/world.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "opencv2/imgcodecs.hpp"
#include "opencv2/imgproc.hpp"
#include "proto/don/v1/descriptors.grpc.pb.h"
#include "proto/don/v1/grasping.grpc.pb.h"
#include "proto/don/v1/jobs.grpc.pb.h"
#include "proto/don/v1/robot.grpc.pb.h"
#include "proto/don/v1/scenes.grpc.pb.h"
#include "proto/don/v1/training.grpc.pb.h"
#include "server/log.h"
#include "server/proto_convert.h"
#include "server/server.h"
#include "tests/server/metrics_scrape.h"
#include "tests/server/training_fixture.h"

namespace don::server {
namespace {
namespace fs = std::filesystem;
using std::chrono::milliseconds;

grpc::Status Call(const std::function<grpc::Status(grpc::ClientContext*)>& call) {
  grpc::ClientContext context;
  return call(&context);
}

void ExpectError(const grpc::Status& status, grpc::StatusCode code, const std::string& words) {
  EXPECT_EQ(status.error_code(), code) << status.error_message();
  EXPECT_NE(status.error_message().find(words), std::string::npos)
      << "\"" << status.error_message() << "\" does not mention \"" << words << "\"";
}

class GraspingServerTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    SetLoggingEnabled(false);
    data_dir_ = new fs::path(fs::temp_directory_path() /
                             ("don_grasping_server_test_" + std::to_string(getpid())));
    fs::remove_all(*data_dir_);
    scene_names_ = new std::vector<std::string>(testing::ImportProcessedScenes(*data_dir_, 2));
    ASSERT_EQ(scene_names_->size(), 2u);
    StartServer();

    // A tiny model. The waits are generous (each poll is an RPC and 10 ms): the job trains at
    // the server's training priority, which a loaded machine starves (session 29 saw 0.04
    // steps/s beside two trainings).
    v1::Job job;
    ASSERT_TRUE(Call([&](auto* c) {
                  return training_->SubmitTraining(c, testing::TinyTraining(*scene_names_, 4),
                                                   &job);
                }).ok());
    job = WaitForJob(job.name(), 36000);
    ASSERT_EQ(job.state(), v1::JOB_STATE_SUCCEEDED) << job.DebugString();
    model_ = new std::string(job.training().model());

    // An object on the simulated table: the last collected arrangement stays there.
    v1::CollectScenesRequest collect;
    collect.add_objects("mug");
    collect.set_scan_duration_s(0.3);
    collect.set_seed(5);
    ASSERT_TRUE(Call([&](auto* c) { return scenes_->CollectScenes(c, collect, &job); }).ok());
    job = WaitForJob(job.name(), 18000);
    ASSERT_EQ(job.state(), v1::JOB_STATE_SUCCEEDED) << job.DebugString();
  }

  static void TearDownTestSuite() {
    StopServer();
    fs::remove_all(*data_dir_);
    delete data_dir_;
    delete scene_names_;
    delete model_;
  }

  void SetUp() override {
    ASSERT_NE(model_, nullptr) << "the suite's setup (training, collection) failed";
    ASSERT_NE(server_, nullptr);
  }

  static void StartServer() {
    ServerOptions options;
    options.address = "127.0.0.1:0";
    options.data_dir = *data_dir_;
    options.camera_scale = 0.25;  // 160x120
    auto server = DonServer::Start(options);
    ASSERT_TRUE(server.ok()) << server.status();
    server_ = server->release();
    grpc::ChannelArguments arguments;
    arguments.SetMaxReceiveMessageSize(64 << 20);
    auto channel = grpc::CreateCustomChannel("127.0.0.1:" + std::to_string(server_->port()),
                                             grpc::InsecureChannelCredentials(), arguments);
    grasping_ = v1::GraspingService::NewStub(channel).release();
    descriptors_ = v1::DescriptorService::NewStub(channel).release();
    training_ = v1::TrainingService::NewStub(channel).release();
    scenes_ = v1::SceneService::NewStub(channel).release();
    jobs_ = v1::JobService::NewStub(channel).release();
    robot_ = v1::RobotService::NewStub(channel).release();
  }

  static void StopServer() {
    delete grasping_;
    delete descriptors_;
    delete training_;
    delete scenes_;
    delete jobs_;
    delete robot_;
    if (server_) server_->Shutdown(milliseconds(100));
    delete server_;
    server_ = nullptr;
  }

  // Polls the job every 10 ms until it ends or `polls` pass.
  static v1::Job WaitForJob(const std::string& name, int polls,
                            const std::function<bool(const v1::Job&)>& done = nullptr) {
    v1::Job job;
    for (int i = 0; i < polls; ++i) {
      v1::GetJobRequest request;
      request.set_name(name);
      EXPECT_TRUE(Call([&](auto* c) { return jobs_->GetJob(c, request, &job); }).ok());
      if (done ? done(job) : job.state() >= v1::JOB_STATE_SUCCEEDED) return job;
      std::this_thread::sleep_for(milliseconds(10));
    }
    ADD_FAILURE() << "timed out waiting on " << name << ": " << job.DebugString();
    return job;
  }

  static v1::ImageSource Frame(int scene, int index) {
    v1::ImageSource source;
    source.set_frame((*scene_names_)[scene] + "/frames/" + std::to_string(index));
    return source;
  }
  static int FirstFrameIndex(int scene) {
    auto log = scene::SceneLog::Open(*data_dir_ / (*scene_names_)[scene]);
    EXPECT_TRUE(log.ok());
    return log->FrameIndices().front();
  }

  static v1::SetReferenceRequest ReferenceRequest(const std::string& request_id, int u, int v) {
    v1::SetReferenceRequest request;
    request.set_request_id(request_id);
    request.set_model(*model_);
    *request.mutable_image() = Frame(0, FirstFrameIndex(0));
    request.set_u(u);
    request.set_v(v);
    request.set_display_name("box corner");
    return request;
  }

  static grpc::Status SetReference(const v1::SetReferenceRequest& request,
                                   v1::Reference* reference) {
    return Call([&](auto* c) { return grasping_->SetReference(c, request, reference); });
  }

  static v1::Reference MakeReference(const std::string& request_id) {
    v1::Reference reference;
    const grpc::Status status = SetReference(ReferenceRequest(request_id, 30, 20), &reference);
    EXPECT_TRUE(status.ok()) << status.error_message();
    return reference;
  }

  static grpc::Status GraspPoint(const v1::GraspPointRequest& request,
                                 v1::GraspPointResponse* response) {
    return Call([&](auto* c) { return grasping_->GraspPoint(c, request, response); });
  }

  // A mug scene collected by the simulated robot (`seed`), its first frame, and a pixel on the
  // mug (nearest its centroid) and one off it, by simulator ground truth.
  struct MugClick {
    std::string scene;
    int index = -1;
    cv::Point on_object{-1, -1}, off_object{-1, -1};
  };
  static void CollectMugScene(uint32_t seed, MugClick* click) {
    v1::CollectScenesRequest collect;
    collect.add_objects("mug");
    collect.set_scan_duration_s(0.3);
    collect.set_seed(seed);
    v1::Job job;
    ASSERT_TRUE(Call([&](auto* c) { return scenes_->CollectScenes(c, collect, &job); }).ok());
    job = WaitForJob(job.name(), 6000);
    ASSERT_EQ(job.state(), v1::JOB_STATE_SUCCEEDED) << job.DebugString();
    click->scene = job.collect_scenes().scenes(0);
    auto log = scene::SceneLog::Open(*data_dir_ / click->scene);
    ASSERT_TRUE(log.ok()) << log.status();
    click->index = log->FrameIndices().front();
    auto truth = sim::ReadGroundTruthFrame(log->ground_truth_dir(), click->index);
    ASSERT_TRUE(truth.ok()) << truth.status();
    const cv::Moments moments = cv::moments(truth->instance > 0, true);
    ASSERT_GT(moments.m00, 0) << "the mug is not in frame " << click->index;
    const cv::Point centre(static_cast<int>(moments.m10 / moments.m00),
                           static_cast<int>(moments.m01 / moments.m00));
    double nearest = 1e9;
    for (int v = 0; v < truth->instance.rows; ++v) {
      for (int u = 0; u < truth->instance.cols; ++u) {
        if (truth->instance.at<uint16_t>(v, u) == 0) {
          click->off_object = cv::Point(u, v);
        } else if (cv::norm(cv::Point(u, v) - centre) < nearest) {
          nearest = cv::norm(cv::Point(u, v) - centre);
          click->on_object = cv::Point(u, v);
        }
      }
    }
    ASSERT_GE(click->off_object.x, 0);
  }

  static fs::path* data_dir_;
  static std::vector<std::string>* scene_names_;
  static std::string* model_;
  static DonServer* server_;
  static v1::GraspingService::Stub* grasping_;
  static v1::DescriptorService::Stub* descriptors_;
  static v1::TrainingService::Stub* training_;
  static v1::SceneService::Stub* scenes_;
  static v1::JobService::Stub* jobs_;
  static v1::RobotService::Stub* robot_;
};

fs::path* GraspingServerTest::data_dir_ = nullptr;
std::vector<std::string>* GraspingServerTest::scene_names_ = nullptr;
std::string* GraspingServerTest::model_ = nullptr;
DonServer* GraspingServerTest::server_ = nullptr;
v1::GraspingService::Stub* GraspingServerTest::grasping_ = nullptr;
v1::DescriptorService::Stub* GraspingServerTest::descriptors_ = nullptr;
v1::TrainingService::Stub* GraspingServerTest::training_ = nullptr;
v1::SceneService::Stub* GraspingServerTest::scenes_ = nullptr;
v1::JobService::Stub* GraspingServerTest::jobs_ = nullptr;
v1::RobotService::Stub* GraspingServerTest::robot_ = nullptr;

// ------------------------------------------------------------------------------------------
// References.

TEST_F(GraspingServerTest, SetReferenceStoresTheModelsDescriptorOfThePixel) {
  v1::SetReferenceRequest request = ReferenceRequest("ref-descriptor", 30, 20);
  request.set_max_views(1);  // the frame's own descriptor (see SetReferenceAveragesViews...)
  v1::Reference reference;
  ASSERT_TRUE(SetReference(request, &reference).ok());
  EXPECT_EQ(reference.name().rfind("references/", 0), 0u) << reference.name();
  EXPECT_EQ(reference.model(), *model_);
  EXPECT_EQ(reference.frame(), request.image().frame());
  EXPECT_EQ(reference.u(), 30);
  EXPECT_EQ(reference.v(), 20);
  EXPECT_EQ(reference.image_width(), 64);
  EXPECT_EQ(reference.image_height(), 48);
  EXPECT_EQ(reference.display_name(), "box corner");
  EXPECT_EQ(reference.views_averaged(), 1);
  EXPECT_EQ(reference.max_views(), 1);
  EXPECT_EQ(reference.single_view_reason(), "one view asked for");
  EXPECT_GT(reference.create_time().seconds(), 0);
  ASSERT_EQ(reference.reference_descriptor().shape_size(), 1);
  ASSERT_EQ(reference.reference_descriptor().shape(0), 3);  // the model's D
  EXPECT_EQ(reference.reference_descriptor().dtype(), v1::DTYPE_FLOAT32);

  // The same descriptor as ComputeDescriptors at that pixel (the frame is at the model's size).
  v1::ComputeDescriptorsRequest compute;
  compute.set_model(*model_);
  *compute.mutable_image() = request.image();
  v1::ComputeDescriptorsResponse descriptors;
  ASSERT_TRUE(Call([&](auto* c) {
                return descriptors_->ComputeDescriptors(c, compute, &descriptors);
              }).ok());
  ASSERT_EQ(descriptors.descriptors().shape(1), 64);
  const float* image = reinterpret_cast<const float*>(descriptors.descriptors().data().data());
  const float* stored =
      reinterpret_cast<const float*>(reference.reference_descriptor().data().data());
  for (int d = 0; d < 3; ++d) EXPECT_NEAR(stored[d], image[(20 * 64 + 30) * 3 + d], 1e-5) << d;

  // Get returns it; a retry with the same request_id returns it without a second reference.
  v1::GetReferenceRequest get;
  get.set_name(reference.name());
  v1::Reference got;
  ASSERT_TRUE(Call([&](auto* c) { return grasping_->GetReference(c, get, &got); }).ok());
  EXPECT_EQ(got.SerializeAsString(), reference.SerializeAsString());
  v1::Reference retried;
  ASSERT_TRUE(SetReference(request, &retried).ok());
  EXPECT_EQ(retried.name(), reference.name());
  // The same request_id with another pixel is a different request.
  ExpectError(SetReference(ReferenceRequest("ref-descriptor", 31, 20), &retried),
              grpc::StatusCode::ALREADY_EXISTS, "request_id");
}

TEST_F(GraspingServerTest, SetReferenceAveragesTheViewsOfAProcessedSceneThatSeeThePixel) {
  // By default the pixel of a processed scene's frame is averaged over the scene's frames that
  // see its point (model::SceneReferenceDescriptor); max_views caps them. The pixel: the one
  // nearest (30, 20) off a depth edge by core's rule, since a click on one is not lifted.
  auto log = scene::SceneLog::Open(*data_dir_ / (*scene_names_)[0]);
  ASSERT_TRUE(log.ok());
  auto depth = log->ReadRenderedDepthMm(FirstFrameIndex(0));
  ASSERT_TRUE(depth.ok()) << depth.status();
  const model::ReferenceViewsOptions rule;
  const int e = rule.edge_radius_px;
  cv::Point flat(-1, -1);
  for (int r = 0; r < 12 && flat.x < 0; ++r) {
    for (int v = 20 - r; v <= 20 + r && flat.x < 0; ++v) {
      for (int u = 30 - r; u <= 30 + r && flat.x < 0; ++u) {
        double lo = 0, hi = 0;
        cv::minMaxLoc((*depth)(cv::Rect(u - e, v - e, 2 * e + 1, 2 * e + 1)), &lo, &hi);
        if (lo > 0 && (hi - lo) * 1e-3 < rule.max_edge_jump_m) flat = cv::Point(u, v);
      }
    }
  }
  ASSERT_GE(flat.x, 0) << "no pixel off a depth edge near (30, 20) in the test scene";
  v1::SetReferenceRequest request = ReferenceRequest("", flat.x, flat.y);
  v1::Reference averaged;
  ASSERT_TRUE(SetReference(request, &averaged).ok());
  EXPECT_EQ(averaged.max_views(), 8);
  EXPECT_GT(averaged.views_averaged(), 1) << averaged.single_view_reason();
  EXPECT_LE(averaged.views_averaged(), 8);
  EXPECT_EQ(averaged.single_view_reason(), "");
  request.set_max_views(2);
  v1::Reference two;
  ASSERT_TRUE(SetReference(request, &two).ok());
  EXPECT_EQ(two.views_averaged(), 2);
  request.set_max_views(1);
  v1::Reference one;
  ASSERT_TRUE(SetReference(request, &one).ok());
  EXPECT_EQ(one.views_averaged(), 1);
  // Averaging changed the descriptor.
  const auto values = [](const v1::Reference& r) {
    const float* data = reinterpret_cast<const float*>(r.reference_descriptor().data().data());
    return std::vector<float>(data, data + r.reference_descriptor().shape(0));
  };
  EXPECT_NE(values(averaged), values(one));
  request.set_max_views(65);
  ExpectError(SetReference(request, &one), grpc::StatusCode::INVALID_ARGUMENT, "max_views");
  request.set_max_views(-1);
  ExpectError(SetReference(request, &one), grpc::StatusCode::INVALID_ARGUMENT, "max_views");
}

TEST_F(GraspingServerTest, SetReferenceFromAnUploadedImage) {
  auto log = scene::SceneLog::Open(*data_dir_ / (*scene_names_)[1]);
  ASSERT_TRUE(log.ok());
  auto rgb = log->ReadRgb(log->FrameIndices().front());
  ASSERT_TRUE(rgb.ok());
  v1::SetReferenceRequest request;
  request.set_model(*model_);
  ASSERT_TRUE(ImageToProto(*rgb, request.mutable_image()->mutable_image()).ok());
  request.set_u(63);
  request.set_v(47);
  v1::Reference reference;
  ASSERT_TRUE(SetReference(request, &reference).ok());
  EXPECT_TRUE(reference.frame().empty());
  EXPECT_EQ(reference.u(), 63);
  EXPECT_EQ(reference.reference_descriptor().shape(0), 3);
  EXPECT_EQ(reference.views_averaged(), 1);  // no depth or pose with an uploaded image
  EXPECT_NE(reference.single_view_reason().find("uploaded"), std::string::npos);
}

TEST_F(GraspingServerTest, SetReferenceErrorsNameTheField) {
  v1::Reference reference;
  ExpectError(SetReference(ReferenceRequest("", 64, 10), &reference),
              grpc::StatusCode::INVALID_ARGUMENT, "pixel (64, 10) outside the 64x48");
  ExpectError(SetReference(ReferenceRequest("", 10, -1), &reference),
              grpc::StatusCode::INVALID_ARGUMENT, "u, v");

  v1::SetReferenceRequest request = ReferenceRequest("", 1, 1);
  request.set_model("models/nosuchmodel");
  ExpectError(SetReference(request, &reference), grpc::StatusCode::NOT_FOUND,
              "model: model models/nosuchmodel not found");
  request.set_model("jobs/x");
  ExpectError(SetReference(request, &reference), grpc::StatusCode::INVALID_ARGUMENT, "model");

  request = ReferenceRequest("", 1, 1);
  request.mutable_image()->set_frame("scenes/nosuchscene/frames/0");
  ExpectError(SetReference(request, &reference), grpc::StatusCode::NOT_FOUND, "image.frame");
  request.mutable_image()->set_frame((*scene_names_)[0] + "/frames/99999");
  ExpectError(SetReference(request, &reference), grpc::StatusCode::NOT_FOUND, "no frame 99999");
  request.mutable_image()->set_frame("scenes/../../etc/frames/0");
  ExpectError(SetReference(request, &reference), grpc::StatusCode::INVALID_ARGUMENT,
              "image.frame");

  // An uploaded image whose data does not match its size.
  request = ReferenceRequest("", 1, 1);
  v1::Image* image = request.mutable_image()->mutable_image();
  image->set_width(32);
  image->set_height(32);
  image->set_encoding(v1::Image::ENCODING_RGB8);
  image->set_data(std::string(32 * 31 * 3, '\x40'));
  ExpectError(SetReference(request, &reference), grpc::StatusCode::INVALID_ARGUMENT,
              "image.image.data");
  request.clear_image();
  ExpectError(SetReference(request, &reference), grpc::StatusCode::INVALID_ARGUMENT,
              "image is required");
}

TEST_F(GraspingServerTest, ListPagesAndDeleteRemovesReferences) {
  std::vector<std::string> names;
  for (int i = 0; i < 3; ++i) names.push_back(MakeReference("ref-list-" + std::to_string(i)).name());
  // Newest first, two per page, filtered by model.
  std::vector<std::string> listed;
  std::string token;
  do {
    v1::ListReferencesRequest request;
    request.set_page_size(2);
    request.set_page_token(token);
    request.set_model(*model_);
    v1::ListReferencesResponse response;
    ASSERT_TRUE(Call([&](auto* c) { return grasping_->ListReferences(c, request, &response); })
                    .ok());
    EXPECT_LE(response.references_size(), 2);
    for (const auto& reference : response.references()) listed.push_back(reference.name());
    token = response.next_page_token();
  } while (!token.empty());
  ASSERT_GE(listed.size(), 3u);
  EXPECT_EQ(listed[0], names[2]);
  EXPECT_EQ(listed[1], names[1]);
  EXPECT_EQ(listed[2], names[0]);

  v1::ListReferencesRequest other_model;
  other_model.set_model("models/othermodel");
  v1::ListReferencesResponse none;
  ASSERT_TRUE(Call([&](auto* c) { return grasping_->ListReferences(c, other_model, &none); })
                  .ok());
  EXPECT_EQ(none.references_size(), 0);

  v1::DeleteReferenceRequest remove;
  remove.set_name(names[1]);
  v1::DeleteReferenceResponse removed;
  ASSERT_TRUE(Call([&](auto* c) { return grasping_->DeleteReference(c, remove, &removed); }).ok());
  ExpectError(Call([&](auto* c) { return grasping_->DeleteReference(c, remove, &removed); }),
              grpc::StatusCode::NOT_FOUND, names[1]);
  v1::GetReferenceRequest get;
  get.set_name(names[1]);
  v1::Reference reference;
  ExpectError(Call([&](auto* c) { return grasping_->GetReference(c, get, &reference); }),
              grpc::StatusCode::NOT_FOUND, "not found");
  get.set_name("references/Bad/Name");
  ExpectError(Call([&](auto* c) { return grasping_->GetReference(c, get, &reference); }),
              grpc::StatusCode::INVALID_ARGUMENT, "name");
}

// ------------------------------------------------------------------------------------------
// GraspPoint.

TEST_F(GraspingServerTest, GraspPointRunsThePipelineOnTheSimulatedRobot) {
  const v1::Reference reference = MakeReference("ref-grasp");
  v1::GraspPointRequest request;
  request.set_request_id("grasp-accept-all");
  request.set_reference(reference.name());
  request.set_viewpoint_count(3);
  request.set_match_threshold(1e9);  // every view's best match counts
  request.set_min_agreeing_views(1);  // even when the tiny model's matches disagree
  request.set_execute(true);
  request.set_max_attempts(3);  // retry up to twice if a grasp does not hold
  request.set_return_images(true);
  v1::GraspPointResponse response;
  const grpc::Status status = GraspPoint(request, &response);
  ASSERT_TRUE(status.ok()) << status.error_message();
  EXPECT_NE(response.outcome(), v1::GraspPointResponse::OUTCOME_UNSPECIFIED);
  EXPECT_NE(response.outcome(), v1::GraspPointResponse::OUTCOME_NO_MATCH);
  EXPECT_EQ(response.reference(), reference.name());
  EXPECT_EQ(response.model(), *model_);
  EXPECT_EQ(response.match_threshold(), 1e9);
  EXPECT_EQ(response.request_id(), "grasp-accept-all");
  ASSERT_EQ(response.views_size(), 3);
  for (const v1::ViewMatch& view : response.views()) {
    EXPECT_TRUE(view.accepted());
    EXPECT_GE(view.u(), -0.5);
    EXPECT_LT(view.u(), 160);
    EXPECT_GE(view.v(), -0.5);
    EXPECT_LT(view.v(), 120);
    EXPECT_GE(view.distance(), 0.0f);
    EXPECT_EQ(view.rgb().width(), 160);
    EXPECT_EQ(view.rgb().height(), 120);
    EXPECT_EQ(view.rgb().data().size(), 160u * 120 * 3);
    // The cameras look down at the workspace from 0.55 m.
    EXPECT_NEAR(view.x_wc().translation_m().z(), 0.05 + 0.55 * std::sin(0.9), 1e-6);
    if (view.has_depth()) EXPECT_TRUE(view.depth_detail().empty());
    // Multi-view voting (on by default) may triangulate another pixel than the best match.
    if (view.voted()) {
      EXPECT_GE(view.voted_u(), -0.5);
      EXPECT_LT(view.voted_u(), 160);
      EXPECT_GE(view.voted_v(), -0.5);
      EXPECT_LT(view.voted_v(), 120);
    }
  }
  const bool located = response.outcome() == v1::GraspPointResponse::OUTCOME_MATCH_FOUND ||
                       response.outcome() == v1::GraspPointResponse::OUTCOME_NO_GRASP;
  EXPECT_EQ(response.has_point(), located) << response.detail();
  if (located) {
    EXPECT_EQ(response.point().covariance_w_size(), 9);
    EXPECT_GE(response.point().std_dev_m(), 0.0);
    // Triangulated: the views that voted for the point when voting chose it, else the
    // accepted views (all 3 here).
    int voted = 0;
    for (const v1::ViewMatch& view : response.views()) voted += view.voted();
    EXPECT_EQ(response.point().inlier_views() + response.point().outlier_views(),
              voted > 0 ? voted : 3);
    int inliers = 0;
    for (const v1::ViewMatch& view : response.views()) inliers += view.inlier();
    EXPECT_EQ(inliers, response.point().inlier_views());
  }
  const bool found = response.outcome() == v1::GraspPointResponse::OUTCOME_MATCH_FOUND;
  EXPECT_EQ(response.has_grasp(), found);
  EXPECT_EQ(response.executed(), found);
  EXPECT_EQ(response.detail().empty(), found) << response.detail();
  if (found) {
    EXPECT_GT(response.grasp().approach_distance_m(), 0.0);
    EXPECT_GT(response.grasp().feasible_candidates(), 0);
    EXPECT_TRUE(response.has_execution());
    // Every executed grasp is listed: the plan's best first, retries only after failed holds,
    // and `execution` is the last one's.
    ASSERT_GE(response.attempts_size(), 1);
    ASSERT_LE(response.attempts_size(), 3);
    EXPECT_EQ(response.attempts(0).candidate(), 0);
    EXPECT_EQ(response.attempts(0).x_wg().SerializeAsString(),
              response.grasp().x_wg().SerializeAsString());
    for (int i = 0; i + 1 < response.attempts_size(); ++i) {
      EXPECT_FALSE(response.attempts(i).execution().held()) << i;
      EXPECT_LT(response.attempts(i).candidate(), response.attempts(i + 1).candidate());
    }
    for (const v1::GraspAttempt& attempt : response.attempts()) EXPECT_EQ(attempt.scan(), 0);
    EXPECT_EQ(response.rescans(), 0);  // retry_rescan is off
    EXPECT_EQ(response.attempts(response.attempts_size() - 1).execution().SerializeAsString(),
              response.execution().SerializeAsString());
  } else {
    EXPECT_EQ(response.attempts_size(), 0);
  }
  EXPECT_GT(response.latency().total_s(), 0.0);
  EXPECT_GT(response.latency().inference_s(), 0.0);  // the network ran on every view
  EXPECT_GE(response.latency().total_s(), response.latency().capture_s() +
                                              response.latency().inference_s() +
                                              response.latency().matching_s());

  // A retry with the same request_id returns the first result (same latencies: not rerun).
  v1::GraspPointResponse retried;
  ASSERT_TRUE(GraspPoint(request, &retried).ok());
  EXPECT_EQ(retried.SerializeAsString(), response.SerializeAsString());
  request.set_viewpoint_count(2);
  ExpectError(GraspPoint(request, &retried), grpc::StatusCode::ALREADY_EXISTS, "request_id");

  // A threshold no match reaches: NO_MATCH, nothing located, nothing executed.
  request.clear_request_id();
  request.set_match_threshold(1e-12);
  request.set_return_images(false);
  v1::GraspPointResponse no_match;
  ASSERT_TRUE(GraspPoint(request, &no_match).ok());
  EXPECT_EQ(no_match.outcome(), v1::GraspPointResponse::OUTCOME_NO_MATCH);
  EXPECT_NE(no_match.detail().find("no match"), std::string::npos) << no_match.detail();
  ASSERT_EQ(no_match.views_size(), 2);
  for (const v1::ViewMatch& view : no_match.views()) {
    EXPECT_FALSE(view.accepted());
    EXPECT_FALSE(view.has_rgb());
  }
  EXPECT_FALSE(no_match.has_point());
  EXPECT_FALSE(no_match.executed());

  // With retry_rescan, each retry comes from a new search: attempt i from rescan i.
  request.set_match_threshold(1e9);
  request.set_retry_rescan(true);
  v1::GraspPointResponse rescanned;
  ASSERT_TRUE(GraspPoint(request, &rescanned).ok());
  if (rescanned.outcome() == v1::GraspPointResponse::OUTCOME_MATCH_FOUND) {
    ASSERT_GE(rescanned.attempts_size(), 1);
    for (int i = 0; i < rescanned.attempts_size(); ++i) {
      EXPECT_EQ(rescanned.attempts(i).scan(), i);
    }
    const bool stopped_by_rescan = absl::StartsWith(rescanned.retry_detail(), "rescan");
    EXPECT_EQ(rescanned.rescans(), rescanned.attempts_size() - 1 + (stopped_by_rescan ? 1 : 0))
        << rescanned.retry_detail();
    EXPECT_EQ(rescanned.latency().rescan_s() > 0, rescanned.rescans() > 0);
  }
}

TEST_F(GraspingServerTest, GraspPointStageTimesReachTheMetrics) {
  const auto scrape = [] {
    return testing::ParseExposition(
        testing::Body(testing::HttpGet(server_->metrics_port(), "/metrics")));
  };
  const char* stages[] = {"capture",  "inference", "matching", "triangulation",
                          "planning", "execution", "rescan",   "total"};
  const std::vector<testing::Sample> before = scrape();
  const v1::Reference reference = MakeReference("ref-stage-metrics");
  v1::GraspPointRequest request;
  request.set_reference(reference.name());
  request.set_viewpoint_count(2);
  request.set_match_threshold(1e9);
  request.set_min_agreeing_views(1);
  v1::GraspPointResponse response;
  const grpc::Status status = GraspPoint(request, &response);
  ASSERT_TRUE(status.ok()) << status.error_message();
  const std::vector<testing::Sample> after = scrape();
  const v1::GraspPointLatency& latency = response.latency();
  const double seconds[] = {latency.capture_s(),  latency.inference_s(), latency.matching_s(),
                            latency.triangulation_s(), latency.planning_s(),
                            latency.execution_s(), latency.rescan_s(),   latency.total_s()};
  EXPECT_GT(latency.capture_s(), 0);
  EXPECT_GT(latency.inference_s(), 0);
  for (int i = 0; i < 8; ++i) {
    const std::map<std::string, std::string> stage = {{"stage", stages[i]}};
    EXPECT_EQ(testing::Sum(after, "don_grasp_stage_seconds_count", stage) -
                  testing::Sum(before, "don_grasp_stage_seconds_count", stage),
              1)
        << stages[i];
    EXPECT_NEAR(testing::Sum(after, "don_grasp_stage_seconds_sum", stage) -
                    testing::Sum(before, "don_grasp_stage_seconds_sum", stage),
                seconds[i], 1e-6)
        << stages[i];
  }
  // The views' descriptors went through the batcher: at least one image per view.
  EXPECT_GE(testing::Sum(after, "don_descriptor_batch_size_sum") -
                testing::Sum(before, "don_descriptor_batch_size_sum"),
            2);
  // A call that fails records no stage times.
  request.set_reference("references/does-not-exist");
  EXPECT_FALSE(GraspPoint(request, &response).ok());
  EXPECT_EQ(testing::Sum(scrape(), "don_grasp_stage_seconds_count", {{"stage", "total"}}),
            testing::Sum(after, "don_grasp_stage_seconds_count", {{"stage", "total"}}));
}

TEST_F(GraspingServerTest, GraspPointLooksCloserWhenAsked) {
  const v1::Reference reference = MakeReference("ref-closer");
  v1::GraspPointRequest request;
  request.set_reference(reference.name());
  request.set_viewpoint_count(3);
  request.set_match_threshold(1e9);
  request.set_min_agreeing_views(1);
  request.set_execute(false);
  // Without look_closer: no close view.
  v1::GraspPointResponse plain;
  ASSERT_TRUE(GraspPoint(request, &plain).ok());
  ASSERT_TRUE(plain.has_point()) << plain.detail();
  EXPECT_FALSE(plain.has_closer());

  // Locate only: the close view is reported, the point stays where the views put it.
  v1::LookCloser* closer = request.mutable_look_closer();
  closer->set_enabled(true);
  closer->set_mode(v1::LookCloser::MODE_LOCATE_ONLY);
  v1::GraspPointResponse located;
  ASSERT_TRUE(GraspPoint(request, &located).ok());
  ASSERT_TRUE(located.has_point()) << located.detail();
  ASSERT_TRUE(located.has_closer());
  const v1::CloserView& view = located.closer();
  EXPECT_FALSE(view.used());
  EXPECT_EQ(located.point().p_w().SerializeAsString(), view.p_w_before().SerializeAsString());
  ASSERT_TRUE(view.has_depth()) << view.detail();
  // It says why the point would not have moved, if it would not (the tiny model's match may
  // lie beyond the 12 mm cap).
  EXPECT_TRUE(view.detail().empty() || view.detail().find("too far") != std::string::npos)
      << view.detail();
  // The camera went 0.40 m (the default) from the point, and matched near the image centre,
  // within the search disk of 2 cm around the point.
  const Eigen::Vector3d p(view.p_w_before().x(), view.p_w_before().y(), view.p_w_before().z());
  const Eigen::Vector3d camera(view.x_wc().translation_m().x(), view.x_wc().translation_m().y(),
                               view.x_wc().translation_m().z());
  EXPECT_NEAR((camera - p).norm(), 0.40, 1e-3);
  EXPECT_GE(view.distance(), 0.0f);
  EXPECT_NEAR(view.u(), 80, 20);
  EXPECT_NEAR(view.v(), 60, 20);

  // Replace, with a generous cap: the close view's depth point becomes the located point.
  closer->set_mode(v1::LookCloser::MODE_REPLACE);
  closer->set_max_move_m(0.2);
  v1::GraspPointResponse replaced;
  ASSERT_TRUE(GraspPoint(request, &replaced).ok());
  ASSERT_TRUE(replaced.has_closer());
  ASSERT_TRUE(replaced.closer().has_depth()) << replaced.closer().detail();
  EXPECT_TRUE(replaced.closer().used()) << replaced.closer().detail();
  EXPECT_EQ(replaced.point().p_w().SerializeAsString(),
            replaced.closer().p_w_depth().SerializeAsString());
}

TEST_F(GraspingServerTest, GraspPointErrors) {
  const v1::Reference reference = MakeReference("ref-errors");
  v1::GraspPointRequest request;
  request.set_reference("references/nosuchreference");
  v1::GraspPointResponse response;
  ExpectError(GraspPoint(request, &response), grpc::StatusCode::NOT_FOUND,
              "reference: reference references/nosuchreference not found");
  request.set_reference("models/x");
  ExpectError(GraspPoint(request, &response), grpc::StatusCode::INVALID_ARGUMENT, "reference");
  request.set_reference(reference.name());
  request.set_viewpoint_count(17);
  ExpectError(GraspPoint(request, &response), grpc::StatusCode::INVALID_ARGUMENT,
              "viewpoint_count");
  request.set_viewpoint_count(1);
  request.set_match_threshold(-1);
  ExpectError(GraspPoint(request, &response), grpc::StatusCode::INVALID_ARGUMENT,
              "match_threshold");
  request.set_match_threshold(1e9);
  request.set_min_agreeing_views(-1);
  ExpectError(GraspPoint(request, &response), grpc::StatusCode::INVALID_ARGUMENT,
              "min_agreeing_views");
  request.set_min_agreeing_views(0);
  for (int max_attempts : {-1, 21}) {
    request.set_max_attempts(max_attempts);
    ExpectError(GraspPoint(request, &response), grpc::StatusCode::INVALID_ARGUMENT,
                "max_attempts is " + std::to_string(max_attempts));
  }
  request.set_max_attempts(0);
  for (int alternative_points : {-2, 9}) {
    request.set_alternative_points(alternative_points);
    ExpectError(GraspPoint(request, &response), grpc::StatusCode::INVALID_ARGUMENT,
                "alternative_points is " + std::to_string(alternative_points));
  }
  request.set_alternative_points(0);
  // look_closer: each field is range-checked, and the message names it.
  v1::LookCloser* closer = request.mutable_look_closer();
  closer->set_enabled(true);
  closer->set_distance_m(5);
  ExpectError(GraspPoint(request, &response), grpc::StatusCode::INVALID_ARGUMENT,
              "look_closer.distance_m is 5");
  closer->set_distance_m(0);
  closer->set_search_radius_m(std::nan(""));
  ExpectError(GraspPoint(request, &response), grpc::StatusCode::INVALID_ARGUMENT,
              "look_closer.search_radius_m");
  closer->set_search_radius_m(0);
  closer->set_min_elevation_deg(-5);
  ExpectError(GraspPoint(request, &response), grpc::StatusCode::INVALID_ARGUMENT,
              "look_closer.min_elevation_deg");
  closer->set_min_elevation_deg(0);
  closer->set_max_move_m(std::numeric_limits<double>::infinity());
  ExpectError(GraspPoint(request, &response), grpc::StatusCode::INVALID_ARGUMENT,
              "look_closer.max_move_m");
  closer->set_max_move_m(0);
  closer->set_mode(static_cast<v1::LookCloser::Mode>(9));
  ExpectError(GraspPoint(request, &response), grpc::StatusCode::INVALID_ARGUMENT,
              "look_closer.mode is 9");
  request.clear_look_closer();

  // E-stopped: refused before anything moves, until Reset.
  v1::RobotStatus robot_status;
  ASSERT_TRUE(Call([&](auto* c) { return robot_->EStop(c, {}, &robot_status); }).ok());
  ExpectError(GraspPoint(request, &response), grpc::StatusCode::FAILED_PRECONDITION,
              "e-stopped");
  ASSERT_TRUE(Call([&](auto* c) { return robot_->Reset(c, {}, &robot_status); }).ok());
  ASSERT_TRUE(GraspPoint(request, &response).ok());
  EXPECT_EQ(response.views_size(), 1);

  // Busy: a collection job holds the robot.
  v1::CollectScenesRequest collect;
  collect.add_objects("mug");
  collect.set_scan_duration_s(600);
  v1::Job job;
  ASSERT_TRUE(Call([&](auto* c) { return scenes_->CollectScenes(c, collect, &job); }).ok());
  WaitForJob(job.name(), 3000, [](const v1::Job& j) {
    return j.state() >= v1::JOB_STATE_SUCCEEDED || j.progress().message().find("frame") !=
                                                       std::string::npos;
  });
  ExpectError(GraspPoint(request, &response), grpc::StatusCode::ABORTED, "robot is busy");
  v1::CancelJobRequest cancel;
  cancel.set_name(job.name());
  ASSERT_TRUE(Call([&](auto* c) { return jobs_->CancelJob(c, cancel, &job); }).ok());
  job = WaitForJob(job.name(), 3000);
  EXPECT_EQ(job.state(), v1::JOB_STATE_CANCELLED);

  // A deleted reference.
  v1::DeleteReferenceRequest remove;
  remove.set_name(reference.name());
  v1::DeleteReferenceResponse removed;
  ASSERT_TRUE(Call([&](auto* c) { return grasping_->DeleteReference(c, remove, &removed); }).ok());
  ExpectError(GraspPoint(request, &response), grpc::StatusCode::NOT_FOUND, reference.name());
}

TEST_F(GraspingServerTest, GraspPointSimulatedTrialRearrangesAndScoresWithGroundTruth) {
  // A collected scene (with simulator ground truth) and a pixel on its object.
  MugClick click;
  ASSERT_NO_FATAL_FAILURE(CollectMugScene(9, &click));
  const std::string scene = click.scene;
  const int index = click.index;
  const cv::Point on_object = click.on_object, off_object = click.off_object;
  auto log = scene::SceneLog::Open(*data_dir_ / scene);
  ASSERT_TRUE(log.ok()) << log.status();

  v1::SetReferenceRequest set;
  set.set_model(*model_);
  set.mutable_image()->set_frame(scene + "/frames/" + std::to_string(index));
  set.set_u(on_object.x);
  set.set_v(on_object.y);
  set.set_return_image(true);
  v1::Reference reference;
  ASSERT_TRUE(SetReference(set, &reference).ok());
  EXPECT_EQ(reference.image().width(), 160);  // returned on request ...
  EXPECT_EQ(reference.image().data().size(), 160u * 120 * 3);
  v1::Reference stored;
  v1::GetReferenceRequest get;
  get.set_name(reference.name());
  ASSERT_TRUE(Call([&](auto* c) { return grasping_->GetReference(c, get, &stored); }).ok());
  EXPECT_FALSE(stored.has_image());  // ... but not stored

  v1::GraspPointRequest request;
  request.set_reference(reference.name());
  request.set_viewpoint_count(3);
  request.set_match_threshold(1e9);
  request.set_execute(true);
  request.mutable_simulated_trial()->set_seed(7);
  request.mutable_simulated_trial()->set_deformation(0.5);
  v1::GraspPointResponse first;
  grpc::Status status = GraspPoint(request, &first);
  ASSERT_TRUE(status.ok()) << status.error_message();
  ASSERT_TRUE(first.has_simulated_trial());
  const v1::SimulatedTrialResult& trial = first.simulated_trial();
  EXPECT_EQ(trial.seed(), 7u);
  EXPECT_EQ(trial.object().rfind("mug (", 0), 0u) << trial.object();
  EXPECT_EQ(trial.success_radius_m(), 0.02);
  // On the table, in the workspace around (0.6, 0, 0).
  EXPECT_NEAR(trial.p_w_true().x(), 0.6, 0.4);
  EXPECT_NEAR(trial.p_w_true().y(), 0.0, 0.4);
  EXPECT_GE(trial.p_w_true().z(), 0.0);
  EXPECT_LT(trial.p_w_true().z(), 0.3);
  EXPECT_EQ(trial.has_point_error_m(), first.has_point());
  if (first.has_point()) {
    const v1::Vector3& p = first.point().p_w();
    const v1::Vector3& t = trial.p_w_true();
    EXPECT_NEAR(trial.point_error_m(),
                std::sqrt((p.x() - t.x()) * (p.x() - t.x()) + (p.y() - t.y()) * (p.y() - t.y()) +
                          (p.z() - t.z()) * (p.z() - t.z())),
                1e-9);
  }
  if (trial.success()) {
    EXPECT_TRUE(first.execution().held());
    EXPECT_LE(trial.grasp_error_m(), 0.02);
  }

  // The seed fixes the arrangement; another seed gives another.
  v1::GraspPointResponse again, other;
  request.set_execute(false);
  ASSERT_TRUE(GraspPoint(request, &again).ok());
  EXPECT_EQ(again.simulated_trial().p_w_true().SerializeAsString(),
            trial.p_w_true().SerializeAsString());
  EXPECT_EQ(again.simulated_trial().object(), trial.object());
  EXPECT_FALSE(again.simulated_trial().has_grasp_error_m());  // not executed
  EXPECT_FALSE(again.simulated_trial().success());
  request.mutable_simulated_trial()->set_seed(8);
  ASSERT_TRUE(GraspPoint(request, &other).ok());
  EXPECT_NE(other.simulated_trial().p_w_true().SerializeAsString(),
            trial.p_w_true().SerializeAsString());

  // Errors, before the robot moves.
  request.mutable_simulated_trial()->set_deformation(1.5);
  ExpectError(GraspPoint(request, &other), grpc::StatusCode::INVALID_ARGUMENT,
              "simulated_trial.deformation");
  request.mutable_simulated_trial()->set_deformation(0.5);
  set.set_u(off_object.x);
  set.set_v(off_object.y);
  ASSERT_TRUE(SetReference(set, &reference).ok());
  request.set_reference(reference.name());
  ExpectError(GraspPoint(request, &other), grpc::StatusCode::FAILED_PRECONDITION,
              "shows no object");
  // A scene without ground truth (as an imported one).
  request.set_reference(first.reference());
  fs::remove(log->ground_truth_dir() / "world.yaml");
  ExpectError(GraspPoint(request, &other), grpc::StatusCode::FAILED_PRECONDITION,
              "no simulator ground truth");
  v1::SetReferenceRequest upload = set;
  v1::Image* image = upload.mutable_image()->mutable_image();
  image->set_width(32);
  image->set_height(24);
  image->set_encoding(v1::Image::ENCODING_RGB8);
  image->set_data(std::string(32 * 24 * 3, '\x40'));
  upload.set_u(3);
  upload.set_v(3);
  ASSERT_TRUE(SetReference(upload, &reference).ok());
  request.set_reference(reference.name());
  ExpectError(GraspPoint(request, &other), grpc::StatusCode::FAILED_PRECONDITION,
              "uploaded image");
}

// Done-when 1 of issue 27: the same trial through `don grasp`'s core entry point
// (grasp::RunGraspTrial with the tool's matcher, options and robot) and through GraspPoint's
// simulated_trial, same seed: the same outcome, views, located point and grasp, bit for bit.
TEST_F(GraspingServerTest, SimulatedTrialIsTheTrialDonGraspRuns) {
  MugClick click;
  ASSERT_NO_FATAL_FAILURE(CollectMugScene(11, &click));
  const fs::path scene_dir = *data_dir_ / click.scene;
  auto log = scene::SceneLog::Open(scene_dir);
  ASSERT_TRUE(log.ok()) << log.status();
  const int index = click.index, u = click.on_object.x, v = click.on_object.y;

  v1::SetReferenceRequest set;
  set.set_model(*model_);
  set.mutable_image()->set_frame(click.scene + "/frames/" + std::to_string(index));
  set.set_u(u);
  set.set_v(v);
  v1::Reference reference;
  ASSERT_TRUE(SetReference(set, &reference).ok());
  v1::GraspPointRequest request;
  request.set_reference(reference.name());
  request.set_viewpoint_count(3);
  request.set_match_threshold(1e9);
  request.set_min_agreeing_views(1);
  request.set_execute(true);
  request.mutable_simulated_trial()->set_deformation(0.5);

  // The tool's side: its model folder reader, reference descriptor, matcher, ring and robot.
  const auto folder = model::ReadModelFolder(*data_dir_ / "models" / model_->substr(7));
  ASSERT_TRUE(folder.ok()) << folder.status();
  auto network = model::DescriptorModel::Load(folder->weights_path.string());
  ASSERT_TRUE(network.ok()) << network.status();
  const model::DescribeFunction describe = [&](const cv::Mat& rgb) {
    return (*network)->Compute(rgb);
  };
  const cv::Mat reference_rgb = log->ReadRgb(index).value();
  auto descriptor =
      model::ReferenceDescriptorAt(describe, reference_rgb, folder->image_width, u, v);
  ASSERT_TRUE(descriptor.ok()) << descriptor.status();
  auto served_descriptor = FloatVectorFromTensor(reference.reference_descriptor(), "descriptor");
  ASSERT_TRUE(served_descriptor.ok());
  EXPECT_EQ(*served_descriptor, *descriptor);
  robot::SimRobotOptions robot_options;
  robot_options.camera = robot_options.camera.Scaled(0.25);  // as the suite's server
  auto robot = robot::SimRobot::Create(sim::SimWorld::Create().value(), robot_options);
  ASSERT_TRUE(robot.ok()) << robot.status();
  grasp::ViewpointRingOptions ring;
  ring.target_W = (*robot)->world().workspace_centre_W();
  ring.count = 3;
  grasp::GraspPipelineOptions options;
  options.viewpoints_X_WC = grasp::ViewpointRing(ring).value();
  options.match_threshold = 1e9;
  options.min_agreeing_views = 1;
  auto pipeline = grasp::GraspPipeline::Create(options);
  ASSERT_TRUE(pipeline.ok()) << pipeline.status();
  auto library = sim::ObjectLibrary::Create();
  ASSERT_TRUE(library.ok());
  auto clicked = grasp::ClickedPointFromGroundTruth(scene_dir, index, u, v);
  ASSERT_TRUE(clicked.ok()) << clicked.status();
  grasp::TrialSetup setup;
  setup.target = grasp::TrialTargets(*library, *clicked, "", {}).value().front();
  setup.deformation = 0.5;
  const grasp::Matcher matcher =
      grasp::MakeDescriptorMatcher(describe, folder->image_width, *descriptor);

  // Trials 0..2 of `don grasp --seed 21` against three GraspPoints with seeds 21..23. Each must
  // be identical: the arrangement, every view, the located point, the grasp and the score.
  int executed = 0;
  for (uint32_t seed : {21u, 22u, 23u}) {
    SCOPED_TRACE(seed);
    request.mutable_simulated_trial()->set_seed(seed);
    v1::GraspPointResponse served;
    const grpc::Status status = GraspPoint(request, &served);
    ASSERT_TRUE(status.ok()) << status.error_message();
    setup.seed = seed;
    auto local = grasp::RunGraspTrial(**robot, *pipeline, matcher, setup);
    (void)(*robot)->Reset();  // as `don grasp` after each trial
    ASSERT_TRUE(local.ok()) << local.status();

    const grasp::GraspPointOutcome& outcome = local->outcome;
    const v1::SimulatedTrialResult& trial = served.simulated_trial();
    EXPECT_EQ(trial.object(), local->arrangement.description);
    EXPECT_EQ(trial.p_w_true().x(), local->arrangement.truth.p_W_true.x());
    EXPECT_EQ(trial.p_w_true().y(), local->arrangement.truth.p_W_true.y());
    EXPECT_EQ(trial.p_w_true().z(), local->arrangement.truth.p_W_true.z());
    EXPECT_EQ(served.outcome(), static_cast<int>(outcome.result) + 1)
        << served.detail() << " vs " << outcome.detail;
    EXPECT_EQ(served.detail(), outcome.detail);
    ASSERT_EQ(served.views_size(), static_cast<int>(outcome.views.size()));
    for (int i = 0; i < served.views_size(); ++i) {
      EXPECT_EQ(served.views(i).u(), outcome.views[i].match.uv.x()) << i;
      EXPECT_EQ(served.views(i).v(), outcome.views[i].match.uv.y()) << i;
      EXPECT_EQ(served.views(i).distance(), static_cast<float>(outcome.views[i].match.distance));
      EXPECT_EQ(served.views(i).accepted(), outcome.views[i].accepted);
    }
    ASSERT_EQ(served.has_point(), outcome.point.has_value());
    if (outcome.point) {
      EXPECT_EQ(served.point().p_w().x(), outcome.p_W.x());
      EXPECT_EQ(served.point().p_w().y(), outcome.p_W.y());
      EXPECT_EQ(served.point().p_w().z(), outcome.p_W.z());
      EXPECT_EQ(trial.point_error_m(), *local->score.point_error_m);
    }
    ASSERT_EQ(served.has_grasp(), outcome.plan.has_value());
    if (outcome.plan) {
      v1::Pose X_WG;
      PoseToProto(outcome.plan->X_WG, &X_WG);
      EXPECT_EQ(served.grasp().x_wg().SerializeAsString(), X_WG.SerializeAsString());
      EXPECT_EQ(served.grasp().width_m(), outcome.plan->best.width_m);
    }
    EXPECT_EQ(served.executed(), outcome.executed);
    EXPECT_EQ(served.execution().held(), outcome.grasp.held);
    EXPECT_EQ(served.execution().object_name(), outcome.grasp.object_name);
    EXPECT_EQ(trial.has_grasp_error_m(), local->score.final_attempt.has_value() &&
                                             local->score.final_attempt->grasp_error_m.has_value());
    EXPECT_EQ(trial.success(), local->score.success);
    EXPECT_EQ(trial.tight_success(), local->score.tight_success);
    EXPECT_EQ(trial.first_attempt_success(), local->score.first_attempt_success);
    EXPECT_EQ(trial.wrong_object(), local->score.wrong_object);
    executed += served.executed();
  }
  RecordProperty("executed_grasps", executed);
}

// SimulatedTrial's keypoint, trial_object and distractors (`don grasp --reference-keypoint`,
// --trial-objects, --distractors) change what a trial places and aims at; errors name the field.
TEST_F(GraspingServerTest, SimulatedTrialPlacesTheTrialObjectAndDistractors) {
  MugClick click;
  ASSERT_NO_FATAL_FAILURE(CollectMugScene(13, &click));
  v1::SetReferenceRequest set;
  set.set_model(*model_);
  set.mutable_image()->set_frame(click.scene + "/frames/" + std::to_string(click.index));
  set.set_u(click.on_object.x);
  set.set_v(click.on_object.y);
  set.set_max_views(1);
  v1::Reference reference;
  ASSERT_TRUE(SetReference(set, &reference).ok());
  v1::GraspPointRequest request;
  request.set_reference(reference.name());
  request.set_viewpoint_count(1);
  request.set_match_threshold(1e9);
  request.set_min_agreeing_views(1);
  v1::SimulatedTrial* trial = request.mutable_simulated_trial();
  trial->set_seed(31);
  trial->set_deformation(0.3);
  const auto run = [&](v1::GraspPointResponse* response) {
    const grpc::Status status = GraspPoint(request, response);
    ASSERT_TRUE(status.ok()) << status.error_message();
  };
  v1::GraspPointResponse plain;
  ASSERT_NO_FATAL_FAILURE(run(&plain));
  const std::string& placed = plain.simulated_trial().object();
  EXPECT_EQ(placed.rfind("mug (", 0), 0u) << placed;
  EXPECT_EQ(placed.find(", with"), std::string::npos) << placed;

  // keypoint: the same placement, aimed at the mug's handle instead of the clicked point.
  trial->set_keypoint("handle");
  v1::GraspPointResponse handle;
  ASSERT_NO_FATAL_FAILURE(run(&handle));
  EXPECT_EQ(handle.simulated_trial().object(), placed);
  EXPECT_NE(handle.simulated_trial().p_w_true().SerializeAsString(),
            plain.simulated_trial().p_w_true().SerializeAsString());

  // trial_object: another mug instead of the reference's, aimed at its handle.
  trial->set_trial_object("coffee_mug");
  v1::GraspPointResponse other;
  ASSERT_NO_FATAL_FAILURE(run(&other));
  EXPECT_EQ(other.simulated_trial().object().rfind("coffee_mug (", 0), 0u)
      << other.simulated_trial().object();

  // distractors: placed beside the target.
  trial->clear_trial_object();
  trial->clear_keypoint();
  trial->add_distractors("cup");
  trial->add_distractors("toy_train");
  v1::GraspPointResponse cluttered;
  ASSERT_NO_FATAL_FAILURE(run(&cluttered));
  const std::string& cluttered_placed = cluttered.simulated_trial().object();
  EXPECT_EQ(cluttered_placed.rfind("mug (", 0), 0u) << cluttered_placed;
  EXPECT_NE(cluttered_placed.find(", with cup, toy_train"), std::string::npos) << cluttered_placed;

  // Errors, before the robot moves.
  v1::GraspPointResponse response;
  trial->clear_distractors();
  trial->add_distractors("no_such_object");
  ExpectError(GraspPoint(request, &response), grpc::StatusCode::NOT_FOUND,
              "simulated_trial.distractors: ");
  trial->set_distractors(0, "mug");
  ExpectError(GraspPoint(request, &response), grpc::StatusCode::INVALID_ARGUMENT,
              "simulated_trial.distractors lists the target object 'mug'");
  trial->clear_distractors();
  trial->set_keypoint("heel");
  ExpectError(GraspPoint(request, &response), grpc::StatusCode::INVALID_ARGUMENT,
              "simulated_trial.keypoint: object 'mug' has no keypoint 'heel'");
  trial->set_trial_object("coffee_mug");
  ExpectError(GraspPoint(request, &response), grpc::StatusCode::INVALID_ARGUMENT,
              "simulated_trial.keypoint: ");
  trial->set_keypoint("handle");
  trial->set_trial_object("toy_train");
  ExpectError(GraspPoint(request, &response), grpc::StatusCode::INVALID_ARGUMENT,
              "simulated_trial.trial_object: 'toy_train' has no keypoints");
  trial->set_trial_object("no_such_object");
  ExpectError(GraspPoint(request, &response), grpc::StatusCode::NOT_FOUND,
              "simulated_trial.trial_object: ");
  trial->set_trial_object("coffee_mug");
  trial->clear_keypoint();
  ExpectError(GraspPoint(request, &response), grpc::StatusCode::INVALID_ARGUMENT,
              "simulated_trial.trial_object needs simulated_trial.keypoint");
}

// GraspPointRequest.search_min_height_m (`don grasp --search-min-height-mm`): matches are
// searched only that far above the table; core checks its range, the message names the field.
TEST_F(GraspingServerTest, GraspPointSearchesOnlyAboveTheTableWhenAsked) {
  MugClick click;
  ASSERT_NO_FATAL_FAILURE(CollectMugScene(17, &click));
  v1::SetReferenceRequest set;
  set.set_model(*model_);
  set.mutable_image()->set_frame(click.scene + "/frames/" + std::to_string(click.index));
  set.set_u(click.on_object.x);
  set.set_v(click.on_object.y);
  set.set_max_views(1);
  v1::Reference reference;
  ASSERT_TRUE(SetReference(set, &reference).ok());
  v1::GraspPointRequest request;
  request.set_reference(reference.name());
  request.set_viewpoint_count(2);
  request.set_match_threshold(1e9);
  request.set_min_agreeing_views(1);
  request.mutable_simulated_trial()->set_seed(5);
  request.mutable_simulated_trial()->set_deformation(0.3);
  v1::GraspPointResponse everywhere, on_the_mug, above_it;
  ASSERT_TRUE(GraspPoint(request, &everywhere).ok());
  request.set_search_min_height_m(0.006);  // the mug stands ~10 cm tall
  ASSERT_TRUE(GraspPoint(request, &on_the_mug).ok());
  request.set_search_min_height_m(0.5);  // nothing there: no view has pixels to search
  ASSERT_TRUE(GraspPoint(request, &above_it).ok());
  ASSERT_EQ(everywhere.views_size(), 2);
  ASSERT_EQ(on_the_mug.views_size(), 2);
  ASSERT_EQ(above_it.views_size(), 2);
  for (int i = 0; i < 2; ++i) {
    EXPECT_TRUE(everywhere.views(i).accepted()) << i;
    EXPECT_TRUE(std::isfinite(on_the_mug.views(i).distance())) << i;
    EXPECT_FALSE(above_it.views(i).accepted()) << i;
    EXPECT_TRUE(std::isinf(above_it.views(i).distance())) << i;
  }
  EXPECT_EQ(above_it.outcome(), v1::GraspPointResponse::OUTCOME_NO_MATCH);
  for (const double height_m : {-0.01, 2.0, std::nan("")}) {
    request.set_search_min_height_m(height_m);
    v1::GraspPointResponse response;
    ExpectError(GraspPoint(request, &response), grpc::StatusCode::INVALID_ARGUMENT,
                "search_min_height_m is ");
  }
}

TEST_F(GraspingServerTest, ReferencesSurviveARestart) {
  const v1::Reference reference = MakeReference("ref-restart");
  StopServer();
  StartServer();
  v1::GetReferenceRequest get;
  get.set_name(reference.name());
  v1::Reference got;
  ASSERT_TRUE(Call([&](auto* c) { return grasping_->GetReference(c, get, &got); }).ok());
  EXPECT_EQ(got.SerializeAsString(), reference.SerializeAsString());
  // Its request_id is still known.
  v1::Reference retried;
  ASSERT_TRUE(SetReference(ReferenceRequest("ref-restart", 30, 20), &retried).ok());
  EXPECT_EQ(retried.name(), reference.name());
  EXPECT_TRUE(fs::exists(*data_dir_ / "references" / (reference.name().substr(11) + ".pb")));
}

// Issue 26: a fresh server's simulated table is empty; a GraspPoint without simulated_trial can
// only fail, so it says how to put the object there instead of answering NO_MATCH.
TEST_F(GraspingServerTest, GraspPointOnAnEmptySimulatedTableNamesSimulatedTrial) {
  const v1::Reference reference = MakeReference("ref-empty-table");
  StopServer();
  StartServer();  // a new simulated robot: nothing on the table
  v1::GraspPointRequest request;
  request.set_reference(reference.name());
  request.set_match_threshold(1e9);
  request.set_execute(true);
  v1::GraspPointResponse response;
  const grpc::Status status = GraspPoint(request, &response);
  ExpectError(status, grpc::StatusCode::FAILED_PRECONDITION, "simulated table is empty");
  ExpectError(status, grpc::StatusCode::FAILED_PRECONDITION, "simulated_trial");
  ExpectError(status, grpc::StatusCode::FAILED_PRECONDITION,
              "donctl grasp point REFERENCE --sim-trial");
}

// ------------------------------------------------------------------------------------------
// ImportScene and ProcessScene.

// Streams `messages` as one ImportScene call.
grpc::Status Import(v1::SceneService::Stub* scenes,
                    const std::vector<v1::ImportSceneRequest>& messages, v1::Scene* scene) {
  grpc::ClientContext context;
  auto writer = scenes->ImportScene(&context, scene);
  for (const auto& message : messages) {
    if (!writer->Write(message)) break;  // the server ended the call early
  }
  writer->WritesDone();
  return writer->Finish();
}

v1::ImportSceneRequest Header(const std::string& request_id, const geometry::PinholeCamera& camera) {
  v1::ImportSceneRequest message;
  message.mutable_header()->set_request_id(request_id);
  CameraToProto(camera, message.mutable_header()->mutable_camera());
  return message;
}

// A frame of `log` as an upload; odd frames send PNG files, even ones raw pixels.
v1::ImportSceneRequest FrameMessage(const scene::SceneLog& log, int index, bool png) {
  v1::ImportSceneRequest message;
  v1::ImportFrame* frame = message.mutable_frame();
  const cv::Mat rgb = log.ReadRgb(index).value();
  const cv::Mat depth = log.ReadDepthMm(index).value();
  if (png) {
    std::vector<uint8_t> bytes;
    cv::Mat bgr;
    cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
    cv::imencode(".png", bgr, bytes);
    frame->mutable_rgb()->set_encoding(v1::Image::ENCODING_PNG);
    frame->mutable_rgb()->set_width(rgb.cols);
    frame->mutable_rgb()->set_height(rgb.rows);
    frame->mutable_rgb()->set_data(bytes.data(), bytes.size());
    cv::imencode(".png", depth, bytes);
    frame->mutable_depth()->set_encoding(v1::Image::ENCODING_PNG);
    frame->mutable_depth()->set_width(depth.cols);
    frame->mutable_depth()->set_height(depth.rows);
    frame->mutable_depth()->set_data(bytes.data(), bytes.size());
  } else {
    EXPECT_TRUE(ImageToProto(rgb, frame->mutable_rgb()).ok());
    EXPECT_TRUE(ImageToProto(depth, frame->mutable_depth()).ok());
  }
  PoseToProto(log.X_WC(index).value(), frame->mutable_x_wc());
  frame->set_timestamp_ns(log.Frame(index).value().timestamp_ns);
  return message;
}

TEST_F(GraspingServerTest, ImportedSceneIsStoredInTheDonLayoutAndProcessed) {
  // A scan of a box at 160x120 taken outside the server, as a client's own camera would.
  const fs::path work = *data_dir_ / "client-capture";
  const auto made = training::testing::MakeProcessedScenes(work, 1, 0.25, 3.0);
  ASSERT_EQ(made.size(), 1u);
  auto log = scene::SceneLog::Open(made[0]);
  ASSERT_TRUE(log.ok());
  const std::vector<int> indices = log->FrameIndices();
  ASSERT_GE(indices.size(), 4u);
  std::vector<v1::ImportSceneRequest> messages = {Header("import-box", log->camera())};
  for (size_t i = 0; i < indices.size(); ++i) {
    messages.push_back(FrameMessage(*log, indices[i], i % 2 == 1));
  }
  v1::Scene scene;
  const grpc::Status status = Import(scenes_, messages, &scene);
  ASSERT_TRUE(status.ok()) << status.error_message();
  EXPECT_EQ(scene.name().rfind("scenes/", 0), 0u);
  EXPECT_EQ(scene.frame_count(), static_cast<int>(indices.size()));
  EXPECT_EQ(scene.camera().width(), 160);
  EXPECT_FALSE(scene.has_masks());
  EXPECT_FALSE(scene.has_reconstruction());

  // The DON layout, with the uploaded pixels and poses.
  auto stored = scene::SceneLog::Open(*data_dir_ / scene.name());
  ASSERT_TRUE(stored.ok()) << stored.status();
  ASSERT_EQ(stored->FrameIndices().size(), indices.size());
  for (size_t i = 0; i < indices.size(); i += 3) {
    const int index = static_cast<int>(i);
    EXPECT_EQ(cv::norm(stored->ReadRgb(index).value(), log->ReadRgb(indices[i]).value(),
                       cv::NORM_INF),
              0.0);
    EXPECT_EQ(cv::norm(stored->ReadDepthMm(index).value(), log->ReadDepthMm(indices[i]).value(),
                       cv::NORM_INF),
              0.0);
    EXPECT_TRUE(stored->X_WC(index).value().isApprox(log->X_WC(indices[i]).value(), 1e-9));
  }

  // A retry of the same upload returns the same scene.
  v1::Scene again;
  ASSERT_TRUE(Import(scenes_, messages, &again).ok());
  EXPECT_EQ(again.name(), scene.name());

  // Processing: fusion, change detection, masks and rendered depth.
  v1::ProcessSceneRequest process;
  process.set_request_id("process-box");
  process.set_scene(scene.name());
  v1::Job job;
  ASSERT_TRUE(Call([&](auto* c) { return scenes_->ProcessScene(c, process, &job); }).ok());
  EXPECT_EQ(job.type(), v1::JOB_TYPE_PROCESS_SCENE);
  job = WaitForJob(job.name(), 6000);
  ASSERT_EQ(job.state(), v1::JOB_STATE_SUCCEEDED) << job.DebugString();
  EXPECT_EQ(job.process_scene().scene(), scene.name());
  EXPECT_EQ(job.process_scene().frames(), static_cast<int>(indices.size()));
  EXPECT_GE(job.process_scene().objects(), 1);
  EXPECT_GT(job.process_scene().mesh_triangles(), 0);
  // The workspace came from the scan (its gaze point), and the table's up from the data.
  EXPECT_TRUE(job.process_scene().workspace_estimated());
  EXPECT_GT(job.process_scene().table_normal_w().z(), 0.95);
  v1::GetSceneRequest get;
  get.set_name(scene.name());
  ASSERT_TRUE(Call([&](auto* c) { return scenes_->GetScene(c, get, &scene); }).ok());
  EXPECT_TRUE(scene.has_masks());
  EXPECT_TRUE(scene.has_reconstruction());
  fs::remove_all(work);
}

TEST_F(GraspingServerTest, ImportRejectsBadUploadsAndStoresNothing) {
  const geometry::PinholeCamera camera = geometry::PinholeCamera::Carmine().Scaled(0.05);  // 32x24
  const cv::Mat rgb(24, 32, CV_8UC3, cv::Scalar(10, 20, 30));
  const cv::Mat depth(24, 32, CV_16UC1, cv::Scalar(700));
  auto frame = [&](const cv::Mat& colour, const cv::Mat& range) {
    v1::ImportSceneRequest message;
    EXPECT_TRUE(ImageToProto(colour, message.mutable_frame()->mutable_rgb()).ok());
    EXPECT_TRUE(ImageToProto(range, message.mutable_frame()->mutable_depth()).ok());
    PoseToProto(geometry::RigidTransform::Identity(), message.mutable_frame()->mutable_x_wc());
    return message;
  };
  v1::ListScenesResponse before;
  ASSERT_TRUE(Call([&](auto* c) { return scenes_->ListScenes(c, {}, &before); }).ok());

  v1::Scene scene;
  ExpectError(Import(scenes_, {frame(rgb, depth)}, &scene), grpc::StatusCode::INVALID_ARGUMENT,
              "header");
  ExpectError(Import(scenes_, {Header("", camera)}, &scene), grpc::StatusCode::INVALID_ARGUMENT,
              "no frame");
  v1::ImportSceneRequest bad_camera = Header("", camera);
  bad_camera.mutable_header()->mutable_camera()->set_fx(0);
  ExpectError(Import(scenes_, {bad_camera, frame(rgb, depth)}, &scene),
              grpc::StatusCode::INVALID_ARGUMENT, "header.camera");
  const cv::Mat small(20, 32, CV_8UC3, cv::Scalar(0));
  ExpectError(Import(scenes_, {Header("", camera), frame(rgb, depth), frame(small, depth)}, &scene),
              grpc::StatusCode::INVALID_ARGUMENT, "frames[1].rgb: image is 32x20");
  v1::ImportSceneRequest tilted = frame(rgb, depth);
  tilted.mutable_frame()->mutable_x_wc()->mutable_rotation()->set_x(0.5);
  ExpectError(Import(scenes_, {Header("", camera), frame(rgb, depth), tilted}, &scene),
              grpc::StatusCode::INVALID_ARGUMENT, "frames[1].X_WC.rotation");
  v1::ImportSceneRequest not_png = frame(rgb, depth);
  not_png.mutable_frame()->mutable_depth()->set_encoding(v1::Image::ENCODING_PNG);
  ExpectError(Import(scenes_, {Header("", camera), not_png}, &scene),
              grpc::StatusCode::INVALID_ARGUMENT, "frames[0].depth");
  ExpectError(Import(scenes_, {Header("", camera), frame(rgb, depth), Header("", camera)}, &scene),
              grpc::StatusCode::INVALID_ARGUMENT, "second header");

  v1::ListScenesResponse after;
  ASSERT_TRUE(Call([&](auto* c) { return scenes_->ListScenes(c, {}, &after); }).ok());
  EXPECT_EQ(after.scenes_size(), before.scenes_size());
  // No staging folder is left behind either.
  for (const auto& entry : fs::directory_iterator(*data_dir_ / "scenes")) {
    EXPECT_EQ(entry.path().filename().string().rfind(".staging-", 0), std::string::npos)
        << entry.path();
  }
}

TEST_F(GraspingServerTest, ProcessSceneValidatesItsRequest) {
  v1::ProcessSceneRequest request;
  v1::Job job;
  request.set_scene("scenes/nosuchscene");
  ExpectError(Call([&](auto* c) { return scenes_->ProcessScene(c, request, &job); }),
              grpc::StatusCode::NOT_FOUND, "scene: scene scenes/nosuchscene not found");
  request.set_scene("scenes/../models");
  ExpectError(Call([&](auto* c) { return scenes_->ProcessScene(c, request, &job); }),
              grpc::StatusCode::INVALID_ARGUMENT, "scene");
  request.set_scene((*scene_names_)[0]);
  request.set_voxel_size_mm(0.1);
  ExpectError(Call([&](auto* c) { return scenes_->ProcessScene(c, request, &job); }),
              grpc::StatusCode::INVALID_ARGUMENT, "voxel_size_mm");
  request.set_voxel_size_mm(0);
  request.mutable_up_w();  // set, but (0, 0, 0)
  ExpectError(Call([&](auto* c) { return scenes_->ProcessScene(c, request, &job); }),
              grpc::StatusCode::INVALID_ARGUMENT, "up_w");
  request.clear_up_w();
  request.set_workspace_radius_m(9);
  ExpectError(Call([&](auto* c) { return scenes_->ProcessScene(c, request, &job); }),
              grpc::StatusCode::INVALID_ARGUMENT, "workspace_radius_m");
}

}  // namespace
}  // namespace don::server
