#include "core/calib/intrinsics.h"

#include <unistd.h>

#include <cstdio>
#include <filesystem>

#include "gtest/gtest.h"
#include "opencv2/imgcodecs.hpp"

namespace don::calib {
namespace {

const std::filesystem::path kOpenCvData = "/usr/share/doc/opencv-doc/examples/data";

// left01.jpg ... left14.jpg (Debian ships no left10.jpg).
std::vector<std::filesystem::path> LeftImages() {
  std::vector<std::filesystem::path> paths;
  for (int i = 1; i <= 14; ++i) {
    char name[32];
    std::snprintf(name, sizeof(name), "left%02d.jpg", i);
    if (std::filesystem::exists(kOpenCvData / name)) paths.push_back(kOpenCvData / name);
  }
  return paths;
}

TEST(IntrinsicsTest, OpenCvLeftImagesReprojectWithinHalfAPixel) {
  const std::vector<std::filesystem::path> paths = LeftImages();
  if (paths.size() < 10) GTEST_SKIP() << "opencv-doc's left*.jpg not installed in " << kOpenCvData;
  IntrinsicsOptions options;  // 9 x 6 inner corners (square size does not affect intrinsics)
  absl::StatusOr<IntrinsicsReport> report = CalibrateIntrinsicsFromFiles(paths, options);
  ASSERT_TRUE(report.ok()) << report.status();
  std::printf("RMS %.4f px over %d views; %s\n", report->rms_px, report->num_views_used,
              report->camera.DebugString().c_str());
  for (const IntrinsicsViewReport& view : report->views) {
    std::printf("  %-10s found=%d rejected=%d rms=%.4f px\n", view.name.c_str(), view.board_found,
                view.rejected, view.rms_px);
  }
  EXPECT_LE(report->rms_px, 0.5);
  EXPECT_GE(report->num_views_used, 10);
  // OpenCV's own calibration of these images (left_intrinsics.yml): fx ~ 532.8, cx ~ 342.5.
  EXPECT_NEAR(report->camera.fx(), 533, 10);
  EXPECT_NEAR(report->camera.fy(), 533, 10);
  EXPECT_NEAR(report->camera.cx(), 342, 10);
  EXPECT_NEAR(report->camera.cy(), 234, 10);
  EXPECT_EQ(report->camera.width(), 640);
  EXPECT_EQ(report->camera.height(), 480);
}

TEST(IntrinsicsTest, BadViewIsRejected) {
  const std::vector<std::filesystem::path> paths = LeftImages();
  if (paths.size() < 10) GTEST_SKIP() << "opencv-doc's left*.jpg not installed in " << kOpenCvData;
  ChessboardDetectionOptions detection_options;
  detection_options.canonical_order = false;
  std::vector<IntrinsicsView> views;
  for (const auto& path : paths) {
    const cv::Mat image = cv::imread(path.string(), cv::IMREAD_GRAYSCALE);
    auto detection = DetectChessboard(image, ChessboardGeometry{}, detection_options);
    ASSERT_TRUE(detection.ok()) << path << ": " << detection.status();
    views.push_back({path.filename().string(), *detection});
  }
  // Corrupt one view: shift one row of corners by 4 px.
  for (int a = 0; a < 9; ++a) views[3].detection.corners_px[2 * 9 + a].x() += 4.0;
  absl::StatusOr<IntrinsicsReport> report = CalibrateIntrinsics(views, 640, 480);
  ASSERT_TRUE(report.ok()) << report.status();
  EXPECT_TRUE(report->views[3].rejected);
  EXPECT_GT(report->views[3].rms_px, 1.0);
  EXPECT_LE(report->rms_px, 0.5);
  EXPECT_EQ(report->num_views_used, static_cast<int>(views.size()) - 1);
}

TEST(IntrinsicsTest, TooFewViewsIsInvalidArgument) {
  const absl::StatusOr<IntrinsicsReport> report =
      CalibrateIntrinsicsFromFiles({kOpenCvData / "left01.jpg", kOpenCvData / "left02.jpg"});
  ASSERT_FALSE(report.ok());
  EXPECT_EQ(report.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(report.status().message().find("2 chessboard images"), std::string::npos)
      << report.status();
}

TEST(IntrinsicsTest, NoBoardFoundIsFailedPreconditionNamingTheFiles) {
  const std::filesystem::path dir =
      std::filesystem::temp_directory_path() /
      ("don_calib_intrinsics_test_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  std::vector<std::filesystem::path> paths;
  for (int i = 0; i < 5; ++i) {
    cv::Mat blank(480, 640, CV_8UC1, cv::Scalar(100 + 20 * i));
    paths.push_back(dir / ("blank" + std::to_string(i) + ".png"));
    ASSERT_TRUE(cv::imwrite(paths.back().string(), blank));
  }
  const absl::StatusOr<IntrinsicsReport> report = CalibrateIntrinsicsFromFiles(paths);
  ASSERT_FALSE(report.ok());
  EXPECT_EQ(report.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_NE(report.status().message().find("found in 0 of 5"), std::string::npos)
      << report.status();
  EXPECT_NE(report.status().message().find("blank3.png"), std::string::npos) << report.status();
  std::filesystem::remove_all(dir);
}

TEST(IntrinsicsTest, UnreadableFileIsNotFound) {
  std::vector<std::filesystem::path> paths(5, "/nonexistent/board.png");
  const absl::StatusOr<IntrinsicsReport> report = CalibrateIntrinsicsFromFiles(paths);
  ASSERT_FALSE(report.ok());
  EXPECT_EQ(report.status().code(), absl::StatusCode::kNotFound);
}

}  // namespace
}  // namespace don::calib
