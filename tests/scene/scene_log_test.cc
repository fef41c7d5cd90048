#include "core/scene/scene_log.h"

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <random>

#include "core/scene/frame_selection.h"
#include "core/scene/ply_io.h"
#include "gtest/gtest.h"
#include "opencv2/imgcodecs.hpp"

namespace don::scene {
namespace {
namespace fs = std::filesystem;

fs::path TempDir(const std::string& name) {
  const fs::path dir = fs::temp_directory_path() / ("don_scene_test_" + name + "_" +
                                                    std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir;
}

TEST(SceneLogTest, WrittenSceneReadsBackIdentically) {
  const fs::path dir = TempDir("roundtrip");
  geometry::PinholeCamera::Options o;
  o.fx = 533.1;
  o.fy = 534.2;
  o.cx = 320.3;
  o.cy = 238.9;
  o.width = 64;
  o.height = 48;
  o.distortion = {0.05, -0.27, 0.0004, 0.0003, 0.29};
  const auto camera = geometry::PinholeCamera::Create(o).value();
  auto log = SceneLog::Create(dir / "scene", camera);
  ASSERT_TRUE(log.ok()) << log.status();

  std::mt19937 rng(7);
  std::vector<cv::Mat> rgbs, depths;
  std::vector<geometry::RigidTransform> poses;
  for (int i = 0; i < 3; ++i) {
    cv::Mat rgb(48, 64, CV_8UC3), depth(48, 64, CV_16UC1);
    cv::randu(rgb, 0, 255);
    cv::randu(depth, 0, 65535);
    rgb.at<cv::Vec3b>(0, 0) = {255, 0, 0};  // pure red in RGB order
    const auto X_WC = geometry::FromQuaternionTranslation(
        {0.12 + i, -0.69, 0.68, -0.16}, {0.3, -0.006 * i, 0.83});
    ASSERT_TRUE(log->WriteFrame(i * 4, rgb, depth, X_WC, 1523888723371051542LL + i).ok());
    rgbs.push_back(rgb);
    depths.push_back(depth);
    poses.push_back(X_WC);
  }
  ASSERT_TRUE(log->Flush().ok());
  cv::Mat mask = cv::Mat::zeros(48, 64, CV_8UC1);
  mask(cv::Rect(10, 10, 5, 5)) = 1;
  ASSERT_TRUE(log->WriteMask(4, mask).ok());

  auto read = SceneLog::Open(dir / "scene");
  ASSERT_TRUE(read.ok()) << read.status();
  EXPECT_EQ(read->FrameIndices(), (std::vector<int>{0, 4, 8}));
  EXPECT_NEAR(read->camera().fx(), 533.1, 1e-12);
  EXPECT_NEAR(read->camera().distortion().k3, 0.29, 1e-12);
  for (int i = 0; i < 3; ++i) {
    auto rgb = read->ReadRgb(i * 4);
    auto depth = read->ReadDepthMm(i * 4);
    ASSERT_TRUE(rgb.ok() && depth.ok());
    EXPECT_EQ(cv::norm(*rgb, rgbs[i], cv::NORM_INF), 0);
    EXPECT_EQ(cv::norm(*depth, depths[i], cv::NORM_INF), 0);
    EXPECT_EQ(rgb->at<cv::Vec3b>(0, 0), cv::Vec3b(255, 0, 0));
    EXPECT_TRUE(read->X_WC(i * 4)->isApprox(poses[i], 1e-12));
    EXPECT_EQ(read->Frame(i * 4)->timestamp_ns, 1523888723371051542LL + i);
  }
  // The red channel is the first channel of the PNG's RGB (OpenCV would store it as BGR).
  const cv::Mat raw = cv::imread((read->images_dir() / "000000_rgb.png").string());
  EXPECT_EQ(raw.at<cv::Vec3b>(0, 0), cv::Vec3b(0, 0, 255));
  EXPECT_TRUE(read->HasMask(4));
  EXPECT_FALSE(read->HasMask(0));
  EXPECT_EQ(cv::norm(*read->ReadMask(4), mask, cv::NORM_INF), 0);
  fs::remove_all(dir);
}

TEST(SceneLogTest, LoadsFolderInOriginalLayoutWrittenFromTheFormatDescription) {
  // A folder written by hand exactly as DESIGN.md describes the DON layout, not by SceneLog.
  const fs::path dir = TempDir("original");
  const fs::path images = dir / "2018-01-01-00-00-00" / "processed" / "images";
  fs::create_directories(images);
  fs::create_directories(dir / "2018-01-01-00-00-00" / "processed" / "image_masks");
  std::ofstream(images / "camera_info.yaml") << R"(camera_matrix:
  cols: 3
  data: [533.6, 0.0, 319.4, 0.0, 534.8, 236.4, 0.0, 0.0, 1.0]
  rows: 3
distortion_coefficients:
  cols: 5
  data: [0.0, 0.0, 0.0, 0.0, 0.0]
  rows: 1
distortion_model: plumb_bob
image_height: 4
image_width: 6
)";
  std::ofstream(images / "pose_data.yaml") << R"(0:
  camera_to_world:
    quaternion: {w: 1.0, x: 0.0, y: 0.0, z: 0.0}
    translation: {x: 0.1, y: 0.2, z: 0.3}
  depth_image_filename: 000000_depth.png
  rgb_image_filename: 000000_rgb.png
  timestamp: 1523888723371051542
3:
  camera_to_world:
    quaternion: {w: 0.0, x: 1.0, y: 0.0, z: 0.0}
    translation: {x: 0.0, y: 0.0, z: 1.0}
  depth_image_filename: 000003_depth.png
  rgb_image_filename: 000003_rgb.png
  timestamp: 1523888723371051600
)";
  cv::Mat bgr(4, 6, CV_8UC3, cv::Scalar(10, 20, 30));  // B=10 G=20 R=30
  cv::imwrite((images / "000000_rgb.png").string(), bgr);
  cv::Mat depth(4, 6, CV_16UC1, cv::Scalar(812));
  cv::imwrite((images / "000000_depth.png").string(), depth);
  cv::Mat mask = cv::Mat::zeros(4, 6, CV_8UC1);
  mask.at<uint8_t>(1, 2) = 1;
  cv::imwrite((dir / "2018-01-01-00-00-00/processed/image_masks/000000_mask.png").string(), mask);

  auto log = SceneLog::Open(dir / "2018-01-01-00-00-00");
  ASSERT_TRUE(log.ok()) << log.status();
  EXPECT_EQ(log->FrameIndices(), (std::vector<int>{0, 3}));
  EXPECT_TRUE(log->HasImages(0));
  EXPECT_FALSE(log->HasImages(3));  // pose listed, images not shipped
  EXPECT_EQ(log->ReadRgb(0)->at<cv::Vec3b>(0, 0), cv::Vec3b(30, 20, 10));
  EXPECT_EQ(log->ReadDepthMm(0)->at<uint16_t>(2, 3), 812);
  EXPECT_EQ(log->ReadMask(0)->at<uint8_t>(1, 2), 1);
  EXPECT_TRUE(log->X_WC(0)->translation().isApprox(Eigen::Vector3d(0.1, 0.2, 0.3)));
  // w=0, x=1: 180 degrees about x, so camera z (forward) points down world -z.
  EXPECT_TRUE(log->X_WC(3)->linear().col(2).isApprox(Eigen::Vector3d(0, 0, -1)));
  EXPECT_EQ(log->ReadRgb(3).status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(log->Frame(1).status().code(), absl::StatusCode::kNotFound);
  fs::remove_all(dir);
}

TEST(SceneLogTest, ErrorsNameTheProblem) {
  auto missing = SceneLog::Open("/nonexistent/scene");
  ASSERT_FALSE(missing.ok());
  EXPECT_NE(missing.status().message().find("/nonexistent/scene"), std::string::npos);

  const fs::path dir = TempDir("errors");
  auto log = SceneLog::Create(dir / "s", geometry::PinholeCamera::Carmine());
  ASSERT_TRUE(log.ok());
  cv::Mat small_rgb(10, 10, CV_8UC3), small_depth(10, 10, CV_16UC1);
  const absl::Status status = log->WriteFrame(0, small_rgb, small_depth,
                                              geometry::RigidTransform::Identity(), 0);
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(status.message().find("10x10"), std::string::npos);
  EXPECT_FALSE(SceneLog::Create("/proc/cannot_write_here", geometry::PinholeCamera::Carmine()).ok());
  fs::remove_all(dir);
}

TEST(SceneLogTest, ObjectLabelsRoundTripAndMalformedFilesAreNamed) {
  const fs::path dir = TempDir("labels");
  auto log = SceneLog::Create(dir / "s", geometry::PinholeCamera::Carmine());
  ASSERT_TRUE(log.ok());
  auto none = log->ReadObjectLabels();
  ASSERT_TRUE(none.ok()) << none.status();
  EXPECT_TRUE(none->empty());
  ASSERT_TRUE(log->WriteObjectLabels({"sneakers", "hat: stripes"}).ok());
  auto labels = log->ReadObjectLabels();
  ASSERT_TRUE(labels.ok()) << labels.status();
  EXPECT_EQ(*labels, (std::vector<std::string>{"sneakers", "hat: stripes"}));
  EXPECT_EQ(log->WriteObjectLabels({""}).code(), absl::StatusCode::kInvalidArgument);
  std::ofstream(log->scene_info_path()) << "objects: 3\n";
  auto bad = log->ReadObjectLabels();
  EXPECT_EQ(bad.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(bad.status().message().find("scene_info.yaml"), std::string::npos);
  fs::remove_all(dir);
}

TEST(FrameSelectionTest, KeepsFrameAfterEnoughMotion) {
  std::vector<geometry::RigidTransform> poses;
  for (int i = 0; i < 30; ++i) {
    geometry::RigidTransform X = geometry::RigidTransform::Identity();
    X.translation().x() = 0.011 * i;  // 1.1 cm per frame
    poses.push_back(X);
  }
  // Then rotate in place, 2.1 degrees per frame.
  for (int i = 1; i <= 12; ++i) {
    geometry::RigidTransform X = poses[29];
    X.rotate(Eigen::AngleAxisd(i * 2.1 * M_PI / 180.0, Eigen::Vector3d::UnitY()));
    poses.push_back(X);
  }
  const std::vector<int> kept = SelectFramesByMotion(poses);
  EXPECT_EQ(kept, (std::vector<int>{0, 5, 10, 15, 20, 25, 34, 39}));
}

// The real log of the original dataset in ../shared/data (skipped when absent).
TEST(OriginalDatasetTest, PointCloudProjectsOntoRenderedDepth) {
  const fs::path scene = fs::path(DON_SHARED_DATA_DIR) / "don_sample_log" / "2018-04-16-14-25-19";
  if (!fs::exists(scene)) GTEST_SKIP() << "shared data not found at " << scene;
  auto log = SceneLog::Open(scene);
  ASSERT_TRUE(log.ok()) << log.status();
  EXPECT_EQ(log->frames().size(), 438u);
  EXPECT_EQ(log->camera().width(), 640);
  ASSERT_TRUE(log->HasImages(0));
  auto rgb = log->ReadRgb(0);
  ASSERT_TRUE(rgb.ok()) << rgb.status();
  auto rendered = log->ReadRenderedDepthMm(0);
  ASSERT_TRUE(rendered.ok()) << rendered.status();
  auto mask = log->ReadMask(0);
  ASSERT_TRUE(mask.ok()) << mask.status();
  EXPECT_GT(cv::countNonZero(*mask), 1000);

  auto cloud = ReadPly(scene / "processed" / "fusion_pointcloud.ply");
  ASSERT_TRUE(cloud.ok()) << cloud.status();
  ASSERT_GT(cloud->vertices.size(), 100000u);
  const geometry::RigidTransform X_CW = log->X_WC(0)->inverse();
  // Rendered depth is a z-buffer: keep the nearest point per pixel, then compare.
  cv::Mat nearest(480, 640, CV_32F, cv::Scalar(1e9));
  for (const auto& p_W : cloud->vertices) {
    const Eigen::Vector3d p_C = X_CW * p_W.cast<double>();
    if (p_C.z() <= 0.1) continue;
    // The rendered depth was made with the undistorted pinhole model (K only).
    const Eigen::Vector2d uv(log->camera().fx() * p_C.x() / p_C.z() + log->camera().cx(),
                             log->camera().fy() * p_C.y() / p_C.z() + log->camera().cy());
    const int u = static_cast<int>(std::lround(uv.x())), v = static_cast<int>(std::lround(uv.y()));
    if (u < 0 || v < 0 || u >= 640 || v >= 480) continue;
    nearest.at<float>(v, u) = std::min(nearest.at<float>(v, u), static_cast<float>(p_C.z()));
  }
  std::vector<double> errors_mm;
  for (int v = 0; v < 480; ++v) {
    for (int u = 0; u < 640; ++u) {
      const uint16_t d = rendered->at<uint16_t>(v, u);
      const float z = nearest.at<float>(v, u);
      if (d == 0 || z > 1e8) continue;
      errors_mm.push_back(std::abs(z * 1000.0 - d));
    }
  }
  ASSERT_GT(errors_mm.size(), 10000u);
  std::nth_element(errors_mm.begin(), errors_mm.begin() + errors_mm.size() / 2, errors_mm.end());
  const double median_mm = errors_mm[errors_mm.size() / 2];
  RecordProperty("median_error_mm", std::to_string(median_mm));
  EXPECT_LT(median_mm, 4.0) << "camera model / pose convention disagree with the dataset";
}

}  // namespace
}  // namespace don::scene
