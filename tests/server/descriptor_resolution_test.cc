// DescriptorService at the model's resolution (issue 26): a stored frame larger than the
// model's training size is described like a model-size copy of it, matches come back in the
// input image's pixels, and acceptance uses the model's calibrated threshold. A real DonServer
// on a loopback port, a tiny model (ResNet-18, trained at 64x48) on 192x144 scenes: a third of
// the frames' width, so that every third pixel of a frame is the centre of a descriptor pixel
// and a click there is the same click on a model-size copy.

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <functional>
#include <thread>

#include "core/model/model_folder.h"
#include "core/scene/scene_log.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "opencv2/imgproc.hpp"
#include "proto/don/v1/descriptors.grpc.pb.h"
#include "proto/don/v1/models.grpc.pb.h"
#include "proto/don/v1/training.grpc.pb.h"
#include "server/log.h"
#include "server/server.h"
#include "tests/server/training_fixture.h"

namespace don::server {
namespace {
namespace fs = std::filesystem;
using std::chrono::milliseconds;

// A pixel of frame A and where the same surface point is in frame B (reprojected through the
// rendered depth and the poses, visible in B: B's depth agrees within 5 mm). Pixels of A are
// (1 + 3i, 1 + 3j): the centres of the 64x48 grid's pixels.
struct Correspondence {
  cv::Point a;
  cv::Point2d b;
};

std::vector<Correspondence> TrueMatches(const scene::SceneLog& log, int frame_a, int frame_b,
                                        int count) {
  const cv::Mat depth_a = log.ReadRenderedDepthMm(frame_a).value();
  const cv::Mat depth_b = log.ReadRenderedDepthMm(frame_b).value();
  const cv::Mat mask_a = log.ReadMask(frame_a).value();
  const geometry::RigidTransform X_WA = log.X_WC(frame_a).value();
  const geometry::RigidTransform X_WB = log.X_WC(frame_b).value();
  const geometry::RigidTransform X_BA = X_WB.inverse() * X_WA;
  const geometry::PinholeCamera& camera = log.camera();
  std::vector<Correspondence> all;
  for (int v = 1; v < depth_a.rows; v += 3) {
    for (int u = 1; u < depth_a.cols; u += 3) {
      if (mask_a.at<uint8_t>(v, u) == 0 || depth_a.at<uint16_t>(v, u) == 0) continue;
      const Eigen::Vector3d p_AQ =
          camera.BackProject(Eigen::Vector2d(u, v), depth_a.at<uint16_t>(v, u) / 1000.0);
      const Eigen::Vector3d p_BQ = X_BA * p_AQ;
      if (p_BQ.z() <= 0) continue;
      const Eigen::Vector2d uv_b = camera.Project(p_BQ);
      if (!camera.Contains(uv_b)) continue;
      const int ub = static_cast<int>(std::lround(uv_b.x()));
      const int vb = static_cast<int>(std::lround(uv_b.y()));
      if (ub < 0 || vb < 0 || ub >= depth_b.cols || vb >= depth_b.rows) continue;
      const double seen_m = depth_b.at<uint16_t>(vb, ub) / 1000.0;
      if (seen_m == 0 || std::abs(seen_m - p_BQ.z()) > 0.005) continue;
      all.push_back({cv::Point(u, v), cv::Point2d(uv_b.x(), uv_b.y())});
    }
  }
  std::vector<Correspondence> picked;
  for (int i = 0; i < count && !all.empty(); ++i) {
    picked.push_back(all[(all.size() * i) / count]);
  }
  return picked;
}

double Median(std::vector<double> values) {
  if (values.empty()) return 0;
  std::sort(values.begin(), values.end());
  return values[values.size() / 2];
}

class DescriptorResolutionTest : public ::testing::Test {
 protected:
  void SetUp() override {
    SetLoggingEnabled(false);
    data_dir_ = fs::temp_directory_path() /
                ("don_descriptor_resolution_test_" + std::to_string(getpid()));
    fs::remove_all(data_dir_);
    scenes_ = testing::ImportProcessedScenes(data_dir_, 1, /*camera_scale=*/0.3);  // 192x144
    ASSERT_EQ(scenes_.size(), 1u);
    ServerOptions options;
    options.address = "127.0.0.1:0";
    options.data_dir = data_dir_;
    options.camera_scale = 0.25;
    auto server = DonServer::Start(options);
    ASSERT_TRUE(server.ok()) << server.status();
    server_ = std::move(*server);
    grpc::ChannelArguments arguments;
    arguments.SetMaxReceiveMessageSize(64 << 20);
    auto channel = grpc::CreateCustomChannel("127.0.0.1:" + std::to_string(server_->port()),
                                             grpc::InsecureChannelCredentials(), arguments);
    training_ = v1::TrainingService::NewStub(channel);
    models_ = v1::ModelService::NewStub(channel);
    descriptors_ = v1::DescriptorService::NewStub(channel);
  }
  void TearDown() override {
    if (server_) server_->Shutdown(milliseconds(100));
    server_.reset();
    fs::remove_all(data_dir_);
  }

  grpc::Status Simple(const std::function<grpc::Status(grpc::ClientContext*)>& call) {
    grpc::ClientContext context;
    return call(&context);
  }

  // A model trained at 64x48 (a third of the frames' width) for `steps` steps.
  std::string TrainModel(int steps) {
    const auto start = std::chrono::steady_clock::now();
    v1::SubmitTrainingRequest request = testing::TinyTraining(scenes_, steps, 1000);
    // Whole images: in 20 steps the crop-trained default (32x24 crops at this width) learns too
    // little for the resolution comparison below to mean anything.
    request.set_preset("cpu-160x120");
    request.mutable_overrides()->set_image_width(64);
    request.mutable_overrides()->set_matches_per_pair(500);
    v1::Job job;
    const grpc::Status submitted =
        Simple([&](auto* c) { return training_->SubmitTraining(c, request, &job); });
    EXPECT_TRUE(submitted.ok()) << submitted.error_message();
    for (int i = 0; i < 30000; ++i) {
      v1::GetTrainingRequest get;
      get.set_name(job.name());
      EXPECT_TRUE(Simple([&](auto* c) { return training_->GetTraining(c, get, &job); }).ok());
      if (job.state() >= v1::JOB_STATE_SUCCEEDED) break;
      std::this_thread::sleep_for(milliseconds(10));
    }
    EXPECT_EQ(job.state(), v1::JOB_STATE_SUCCEEDED) << job.DebugString();
    std::printf("trained %d steps in %.1f s\n", steps,
                std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
    return job.training().model();
  }

  v1::ImageSource Frame(int index) const {
    v1::ImageSource source;
    source.set_frame(scenes_[0] + "/frames/" + std::to_string(index));
    return source;
  }
  static v1::ImageSource Uploaded(const cv::Mat& rgb) {
    v1::ImageSource source;
    v1::Image* image = source.mutable_image();
    image->set_width(rgb.cols);
    image->set_height(rgb.rows);
    image->set_encoding(v1::Image::ENCODING_RGB8);
    const cv::Mat continuous = rgb.clone();
    image->set_data(std::string(reinterpret_cast<const char*>(continuous.data),
                                continuous.total() * continuous.elemSize()));
    return source;
  }
  // What a client would send for a model trained at 64 px: the frame resized (area).
  static constexpr double kScale = 64.0 / 192.0;
  static cv::Mat ModelSize(const cv::Mat& rgb) {
    cv::Mat small;
    cv::resize(rgb, small, cv::Size(64, 48), 0, 0, cv::INTER_AREA);
    return small;
  }

  v1::FindBestMatchResponse Match(const std::string& model, const v1::ImageSource& reference,
                                  int u, int v, const v1::ImageSource& target,
                                  v1::Resolution resolution = v1::RESOLUTION_UNSPECIFIED) {
    v1::FindBestMatchRequest request;
    request.set_model(model);
    *request.mutable_reference_pixel()->mutable_image() = reference;
    request.mutable_reference_pixel()->set_u(u);
    request.mutable_reference_pixel()->set_v(v);
    *request.add_targets() = target;
    request.set_resolution(resolution);
    v1::FindBestMatchResponse response;
    const grpc::Status status =
        Simple([&](auto* c) { return descriptors_->FindBestMatch(c, request, &response); });
    EXPECT_TRUE(status.ok()) << status.error_message();
    return response;
  }

  // FindBestMatch's `accepted` against the model's threshold and the request's.
  void CheckAcceptance(const std::string& model, const std::vector<int>& frames);

  fs::path data_dir_;
  std::vector<std::string> scenes_;
  std::unique_ptr<DonServer> server_;
  std::unique_ptr<v1::TrainingService::Stub> training_;
  std::unique_ptr<v1::ModelService::Stub> models_;
  std::unique_ptr<v1::DescriptorService::Stub> descriptors_;
};

TEST_F(DescriptorResolutionTest, StoredFullSizeFramesMatchLikeModelSizeImagesAndAcceptByTheModel) {
  const std::string model = TrainModel(20);
  ASSERT_FALSE(model.empty());
  auto log = scene::SceneLog::Open(data_dir_ / scenes_[0]);
  ASSERT_TRUE(log.ok()) << log.status();
  const std::vector<int> frames = log->FrameIndices();
  ASSERT_GE(frames.size(), 4u);
  const int frame_a = frames.front();
  const cv::Mat rgb_a = log->ReadRgb(frame_a).value();
  ASSERT_EQ(rgb_a.size(), cv::Size(192, 144));

  // ComputeDescriptors: the stored frame is described at 64x48, exactly as its model-size copy.
  v1::ComputeDescriptorsRequest compute;
  compute.set_model(model);
  *compute.mutable_image() = Frame(frame_a);
  v1::ComputeDescriptorsResponse stored, small;
  ASSERT_TRUE(
      Simple([&](auto* c) { return descriptors_->ComputeDescriptors(c, compute, &stored); }).ok());
  EXPECT_EQ(stored.descriptors().shape(0), 48);
  EXPECT_EQ(stored.descriptors().shape(1), 64);
  EXPECT_EQ(stored.resolution(), v1::RESOLUTION_MODEL);
  EXPECT_EQ(stored.geometry().image_width(), 192);
  EXPECT_EQ(stored.geometry().image_height(), 144);
  EXPECT_EQ(stored.geometry().descriptor_width(), 64);
  EXPECT_EQ(stored.geometry().descriptor_height(), 48);
  EXPECT_DOUBLE_EQ(stored.geometry().scale(), kScale);
  *compute.mutable_image() = Uploaded(ModelSize(rgb_a));
  ASSERT_TRUE(
      Simple([&](auto* c) { return descriptors_->ComputeDescriptors(c, compute, &small); }).ok());
  EXPECT_DOUBLE_EQ(small.geometry().scale(), 1.0);
  EXPECT_EQ(stored.descriptors().data(), small.descriptors().data());
  // Full resolution only when asked.
  compute.set_resolution(v1::RESOLUTION_INPUT);
  *compute.mutable_image() = Frame(frame_a);
  ASSERT_TRUE(
      Simple([&](auto* c) { return descriptors_->ComputeDescriptors(c, compute, &small); }).ok());
  EXPECT_EQ(small.descriptors().shape(0), 144);
  EXPECT_EQ(small.descriptors().shape(1), 192);
  EXPECT_EQ(small.resolution(), v1::RESOLUTION_INPUT);

  // FindBestMatch on true correspondences between frames of the scene: clicks on the stored
  // 192x144 frames (matches in 192x144 pixels), against the same clicks on model-size copies
  // (matches mapped back to 192x144), and against the network run at 192x144.
  std::vector<double> stored_errors, small_errors, input_errors;
  for (const auto& [index_a, index_b] :
       {std::pair{frames.front(), frames[frames.size() / 3]},
        std::pair{frames[frames.size() / 2], frames.back()}}) {
    const cv::Mat a = log->ReadRgb(index_a).value();
    const cv::Mat b = log->ReadRgb(index_b).value();
    const v1::ImageSource small_a = Uploaded(ModelSize(a)), small_b = Uploaded(ModelSize(b));
    for (const Correspondence& truth : TrueMatches(*log, index_a, index_b, 12)) {
      const v1::FindBestMatchResponse on_stored =
          Match(model, Frame(index_a), truth.a.x, truth.a.y, Frame(index_b));
      ASSERT_EQ(on_stored.matches_size(), 1);
      const v1::Match& m = on_stored.matches(0);
      EXPECT_EQ(m.geometry().image_width(), 192);
      EXPECT_DOUBLE_EQ(m.geometry().scale(), kScale);
      EXPECT_EQ(on_stored.reference_geometry().descriptor_width(), 64);
      stored_errors.push_back(std::hypot(m.u_subpixel() - truth.b.x, m.v_subpixel() - truth.b.y));
      // Integer (u, v): the input pixel at the best descriptor pixel's centre, near the
      // refined position.
      EXPECT_LE(std::abs(m.u() - m.u_subpixel()), 1.6f);
      EXPECT_LE(std::abs(m.v() - m.v_subpixel()), 1.6f);
      EXPECT_EQ((m.u() - 1) % 3, 0);  // a descriptor pixel's centre
      EXPECT_EQ((m.v() - 1) % 3, 0);

      // The client-side route: the same click on the model-size copies, the match mapped back
      // with the same pixel-centre convention: the very same point.
      const v1::FindBestMatchResponse on_small =
          Match(model, small_a, (truth.a.x - 1) / 3, (truth.a.y - 1) / 3, small_b);
      const v1::Match& s = on_small.matches(0);
      const double u_back = (s.u_subpixel() + 0.5) * 3 - 0.5;
      const double v_back = (s.v_subpixel() + 0.5) * 3 - 0.5;
      small_errors.push_back(std::hypot(u_back - truth.b.x, v_back - truth.b.y));
      EXPECT_NEAR(m.u_subpixel(), u_back, 1e-3);
      EXPECT_NEAR(m.v_subpixel(), v_back, 1e-3);
      EXPECT_FLOAT_EQ(m.distance(), s.distance());
      EXPECT_EQ(m.u(), 3 * s.u() + 1);
      EXPECT_EQ(m.v(), 3 * s.v() + 1);
      for (int d = 0; d < on_small.reference_descriptor_size(); ++d) {
        EXPECT_NEAR(on_stored.reference_descriptor(d), on_small.reference_descriptor(d), 1e-5);
      }

      // The same reference descriptor searched in the stored frame and in its model-size copy
      // finds the same point (the target descriptors are identical).
      v1::FindBestMatchRequest by_descriptor;
      by_descriptor.set_model(model);
      v1::Tensor* reference = by_descriptor.mutable_reference_descriptor();
      reference->add_shape(on_small.reference_descriptor_size());
      reference->set_dtype(v1::DTYPE_FLOAT32);
      reference->set_data(std::string(
          reinterpret_cast<const char*>(on_small.reference_descriptor().data()),
          on_small.reference_descriptor_size() * sizeof(float)));
      *by_descriptor.add_targets() = Frame(index_b);
      v1::FindBestMatchResponse same;
      ASSERT_TRUE(Simple([&](auto* c) {
                    return descriptors_->FindBestMatch(c, by_descriptor, &same);
                  }).ok());
      EXPECT_NEAR(same.matches(0).u_subpixel(), u_back, 1e-3);
      EXPECT_NEAR(same.matches(0).v_subpixel(), v_back, 1e-3);
      EXPECT_FLOAT_EQ(same.matches(0).distance(), s.distance());
      EXPECT_FALSE(same.has_reference_geometry());

      const v1::FindBestMatchResponse at_input = Match(model, Frame(index_a), truth.a.x, truth.a.y,
                                                       Frame(index_b), v1::RESOLUTION_INPUT);
      const v1::Match& f = at_input.matches(0);
      EXPECT_DOUBLE_EQ(f.geometry().scale(), 1.0);
      input_errors.push_back(std::hypot(f.u_subpixel() - truth.b.x, f.v_subpixel() - truth.b.y));
    }
  }
  ASSERT_GE(stored_errors.size(), 12u);
  const double stored_median = Median(stored_errors), small_median = Median(small_errors);
  std::printf("RESULT pairs=%zu stored_frame_median_px=%.2f model_size_median_px=%.2f "
              "input_resolution_median_px=%.2f (192x144 frames, model trained at 64x48)\n",
              stored_errors.size(), stored_median, small_median, Median(input_errors));
  // The same accuracy (the same matches, above); run at the frames' own size, the model is
  // far off: it never saw objects that large.
  EXPECT_NEAR(stored_median, small_median, 1e-3);
  EXPECT_LT(stored_median, Median(input_errors));

  // Acceptance: the model's calibrated threshold, or the request's.
  CheckAcceptance(model, frames);
}

void DescriptorResolutionTest::CheckAcceptance(const std::string& model,
                                               const std::vector<int>& frames) {
  v1::GetModelRequest get;
  get.set_name(model);
  v1::Model info;
  ASSERT_TRUE(Simple([&](auto* c) { return models_->GetModel(c, get, &info); }).ok());
  ASSERT_GT(info.metrics().match_threshold(), 0.0);

  v1::FindBestMatchRequest request;
  request.set_model(model);
  *request.mutable_reference_pixel()->mutable_image() = Frame(frames.front());
  request.mutable_reference_pixel()->set_u(70);
  request.mutable_reference_pixel()->set_v(50);
  for (size_t i = 0; i < frames.size(); i += std::max<size_t>(1, frames.size() / 10)) {
    *request.add_targets() = Frame(frames[i]);  // the first is the reference frame
  }
  v1::FindBestMatchResponse response;
  grpc::Status status =
      Simple([&](auto* c) { return descriptors_->FindBestMatch(c, request, &response); });
  ASSERT_TRUE(status.ok()) << status.error_message();
  // The model's default: 1.5 x the calibrated threshold, as GraspPoint.
  EXPECT_NEAR(response.match_threshold(),
              model::kDefaultMatchThresholdFactor * info.metrics().match_threshold(), 1e-5);
  ASSERT_EQ(response.matches_size(), request.targets_size());
  for (const v1::Match& m : response.matches()) {
    EXPECT_EQ(m.accepted(), m.distance() <= response.match_threshold()) << m.DebugString();
  }
  // The reference frame itself: the clicked pixel, in the frame's own 192x144 pixels.
  EXPECT_NEAR(response.matches(0).u_subpixel(), 70, 1.5);
  EXPECT_NEAR(response.matches(0).v_subpixel(), 50, 1.5);

  // A threshold in the request replaces the model's.
  request.set_match_threshold(1e6);
  ASSERT_TRUE(Simple([&](auto* c) { return descriptors_->FindBestMatch(c, request, &response); })
                  .ok());
  EXPECT_DOUBLE_EQ(response.match_threshold(), 1e6);
  for (const v1::Match& m : response.matches()) EXPECT_TRUE(m.accepted());

  // Bad values name their field.
  request.set_match_threshold(-1);
  status = Simple([&](auto* c) { return descriptors_->FindBestMatch(c, request, &response); });
  EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(status.error_message().find("match_threshold"), std::string::npos);
  request.set_match_threshold(0);
  request.set_resolution(static_cast<v1::Resolution>(7));
  status = Simple([&](auto* c) { return descriptors_->FindBestMatch(c, request, &response); });
  EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(status.error_message().find("resolution"), std::string::npos);
  // A pixel outside the input image (not the descriptor image) is refused.
  request.set_resolution(v1::RESOLUTION_MODEL);
  request.mutable_reference_pixel()->set_u(192);
  status = Simple([&](auto* c) { return descriptors_->FindBestMatch(c, request, &response); });
  EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(status.error_message().find("outside the 192x144 reference image"), std::string::npos)
      << status.error_message();
}

}  // namespace
}  // namespace don::server
