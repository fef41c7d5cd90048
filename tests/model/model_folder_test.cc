#include "core/model/model_folder.h"

#include <unistd.h>

#include <fstream>

#include "gtest/gtest.h"

namespace don::model {
namespace {
namespace fs = std::filesystem;

class ModelFolderTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("don_model_folder_test_" + std::to_string(getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    Write(kWeightsFileName, "weights");
  }
  void TearDown() override { fs::remove_all(dir_); }
  void Write(const std::string& name, const std::string& text) {
    std::ofstream(dir_ / name) << text;
  }
  fs::path dir_;
};

TEST_F(ModelFolderTest, ReadsTheTrainingResolutionAndTheCalibratedThreshold) {
  Write(kConfigFileName, "backbone: resnet18\nimage_width: 160\nimage_height: 120\nsteps: 4\n");
  Write(kDescriptorStatsFileName,
        "# comment\nmatch_distance_p50: 0.1\nmatch_distance_p95: 0.3\n"
        "nonmatch_distance_p05: 0.4\nnonmatch_distance_p50: 1.2\nmatch_threshold: 0.3\n"
        "samples: 4000\n");
  for (const fs::path& path : {dir_, dir_ / kWeightsFileName}) {
    const auto folder = ReadModelFolder(path);
    ASSERT_TRUE(folder.ok()) << folder.status();
    EXPECT_EQ(folder->dir, dir_);
    EXPECT_EQ(folder->weights_path, dir_ / kWeightsFileName);
    EXPECT_EQ(folder->image_width, 160);
    EXPECT_EQ(folder->image_height, 120);
    ASSERT_TRUE(folder->statistics.has_value());
    EXPECT_DOUBLE_EQ(folder->statistics->match_threshold, 0.3);
    EXPECT_DOUBLE_EQ(folder->statistics->nonmatch_distance_p50, 1.2);
    EXPECT_EQ(folder->statistics->samples, 4000);
    EXPECT_DOUBLE_EQ(folder->DefaultMatchThreshold(), 1.5 * 0.3);
  }
}

TEST_F(ModelFolderTest, MissingFilesAndBrokenOnes) {
  // Weights alone (imported): no resolution, no threshold.
  auto folder = ReadModelFolder(dir_);
  ASSERT_TRUE(folder.ok()) << folder.status();
  EXPECT_EQ(folder->image_width, 0);
  EXPECT_FALSE(folder->statistics.has_value());
  EXPECT_EQ(folder->DefaultMatchThreshold(), 0.0);
  Write(kConfigFileName, "image_width: [160\n");
  folder = ReadModelFolder(dir_);
  EXPECT_EQ(folder.status().code(), absl::StatusCode::kDataLoss);
  EXPECT_NE(folder.status().message().find(kConfigFileName), std::string::npos);
  fs::remove(dir_ / kWeightsFileName);
  EXPECT_EQ(ReadModelFolder(dir_).status().code(), absl::StatusCode::kNotFound);
}

TEST(ReferenceDescriptorAtTest, DescribesAtTheModelsWidthAndChecksThePixel) {
  // A "model" whose descriptor at (u, v) is (u, v): the reference lands at the pixel's centre
  // mapped to the model's grid, (u + 0.5) * scale - 0.5.
  const DescribeFunction describe = [](const cv::Mat& rgb) -> absl::StatusOr<cv::Mat> {
    cv::Mat descriptors(rgb.rows, rgb.cols, CV_32FC2);
    for (int v = 0; v < rgb.rows; ++v)
      for (int u = 0; u < rgb.cols; ++u) descriptors.at<cv::Vec2f>(v, u) = cv::Vec2f(u, v);
    return descriptors;
  };
  const cv::Mat rgb(120, 160, CV_8UC3, cv::Scalar(10, 20, 30));
  const auto reference = ReferenceDescriptorAt(describe, rgb, 80, 41, 21);
  ASSERT_TRUE(reference.ok()) << reference.status();
  ASSERT_EQ(reference->size(), 2u);
  EXPECT_NEAR((*reference)[0], 41.5 * 0.5 - 0.5, 1e-5);
  EXPECT_NEAR((*reference)[1], 21.5 * 0.5 - 0.5, 1e-5);
  const auto outside = ReferenceDescriptorAt(describe, rgb, 80, 160, 0);
  EXPECT_EQ(outside.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(outside.status().message().find("(160, 0)"), std::string::npos);
}

}  // namespace
}  // namespace don::model
