#include "core/training/crop_window.h"

#include <set>

#include "gtest/gtest.h"
#include "opencv2/imgproc.hpp"

namespace don::training {
namespace {

TEST(CropWindowTest, HoldsTheWholeMaskWhenItFitsAndMovesAtRandom) {
  cv::Mat mask = cv::Mat::zeros(240, 320, CV_8UC1);
  cv::rectangle(mask, cv::Rect(100, 50, 60, 40), cv::Scalar(1), cv::FILLED);
  std::mt19937 rng(5);
  std::set<std::pair<int, int>> corners;
  for (int i = 0; i < 200; ++i) {
    const cv::Rect w = RandomWindowOverMask(mask, {160, 120}, &rng);
    ASSERT_EQ(w.size(), cv::Size(160, 120));
    ASSERT_TRUE((cv::Rect(0, 0, 320, 240) & w) == w) << w;                // inside the image
    ASSERT_TRUE((w & cv::Rect(100, 50, 60, 40)) == cv::Rect(100, 50, 60, 40)) << w;  // holds it
    corners.insert({w.x, w.y});
  }
  EXPECT_GT(corners.size(), 50u);  // x in [0, 100], y in [0, 50]: many placements
}

TEST(CropWindowTest, LiesInsideAMaskLargerThanItAndClampsAtTheBorder) {
  cv::Mat mask = cv::Mat::zeros(240, 320, CV_8UC1);
  cv::rectangle(mask, cv::Rect(20, 10, 250, 200), cv::Scalar(1), cv::FILLED);
  std::mt19937 rng(1);
  for (int i = 0; i < 100; ++i) {
    const cv::Rect w = RandomWindowOverMask(mask, {160, 120}, &rng);
    EXPECT_TRUE((w & cv::Rect(20, 10, 250, 200)) == w) << w;
  }
  // A mask at the image's corner: the window stays inside the image.
  cv::Mat corner = cv::Mat::zeros(240, 320, CV_8UC1);
  corner.at<uint8_t>(239, 319) = 1;
  for (int i = 0; i < 50; ++i) {
    const cv::Rect w = RandomWindowOverMask(corner, {160, 120}, &rng);
    EXPECT_EQ(w, cv::Rect(160, 120, 160, 120));
  }
  // No mask: anywhere inside the image.
  const cv::Rect w = RandomWindowOverMask(cv::Mat::zeros(240, 320, CV_8UC1), {160, 120}, &rng);
  EXPECT_TRUE((cv::Rect(0, 0, 320, 240) & w) == w) << w;
}

TEST(CropWindowTest, FlatIndicesMapIntoTheWindowOrToMinusOne) {
  const cv::Rect w(30, 20, 16, 12);
  const int width = 100;
  EXPECT_EQ(ToWindowIndex(20 * width + 30, width, w), 0);
  EXPECT_EQ(ToWindowIndex(25 * width + 40, width, w), 5 * 16 + 10);
  EXPECT_EQ(ToWindowIndex(31 * width + 45, width, w), 11 * 16 + 15);  // last pixel
  EXPECT_EQ(ToWindowIndex(20 * width + 29, width, w), -1);
  EXPECT_EQ(ToWindowIndex(20 * width + 46, width, w), -1);
  EXPECT_EQ(ToWindowIndex(32 * width + 30, width, w), -1);
  EXPECT_EQ(ToWindowIndex(19 * width + 35, width, w), -1);
}

}  // namespace
}  // namespace don::training
