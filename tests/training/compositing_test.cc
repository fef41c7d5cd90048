#include "core/training/compositing.h"

#include "gtest/gtest.h"

namespace don::training {
namespace {

TEST(CompositingTest, PastesTheMaskedPixelsShiftedAndClipped) {
  cv::Mat source(10, 10, CV_8UC3, cv::Scalar(200, 10, 10));
  cv::Mat mask = cv::Mat::zeros(10, 10, CV_8UC1);
  mask(cv::Rect(2, 3, 4, 2)).setTo(1);  // u 2..5, v 3..4
  cv::Mat target(10, 10, CV_8UC3, cv::Scalar(0, 0, 0));
  const PastedObject pasted = PasteObjectAt(source, mask, 6, 1, &target);
  // Lands at u 8..11 (8, 9 inside), v 4..5.
  EXPECT_EQ(cv::countNonZero(pasted.mask), 4);
  for (int v = 0; v < 10; ++v) {
    for (int u = 0; u < 10; ++u) {
      const bool inside = u >= 8 && v >= 4 && v <= 5;
      EXPECT_EQ(pasted.mask.at<uint8_t>(v, u), inside ? 1 : 0) << u << "," << v;
      EXPECT_EQ(target.at<cv::Vec3b>(v, u)[0], inside ? 200 : 0) << u << "," << v;
    }
  }
}

TEST(CompositingTest, PastesNearTheTargetObjectSoTheyOverlapOften) {
  cv::Mat source(40, 40, CV_8UC3, cv::Scalar(5, 5, 5));
  cv::Mat source_mask = cv::Mat::zeros(40, 40, CV_8UC1);
  source_mask(cv::Rect(0, 0, 8, 8)).setTo(1);  // top-left corner
  cv::Mat target_mask = cv::Mat::zeros(40, 40, CV_8UC1);
  target_mask(cv::Rect(24, 24, 10, 10)).setTo(1);  // bottom right
  std::mt19937 rng(4);
  int overlapping = 0;
  for (int i = 0; i < 50; ++i) {
    cv::Mat target(40, 40, CV_8UC3, cv::Scalar(0, 0, 0));
    const PastedObject pasted = PasteObjectNear(source, source_mask, target_mask, &rng, &target);
    // The centroid of the paste is within a third of the image (+ half the object) of the
    // target's centroid (29, 29), never at the source's own place.
    EXPECT_GE(pasted.dx, 29 - 4 - 14);
    EXPECT_LE(pasted.dx, 29 - 4 + 14);
    overlapping += cv::countNonZero(pasted.mask & target_mask) > 0;
  }
  EXPECT_GT(overlapping, 10);
}

TEST(CompositingTest, DropsMatchesHiddenInEitherImage) {
  cv::Mat pasted_a = cv::Mat::zeros(4, 4, CV_8UC1), pasted_b = cv::Mat::zeros(4, 4, CV_8UC1);
  pasted_a.at<uint8_t>(0, 1) = 1;  // flat 1
  pasted_b.at<uint8_t>(2, 2) = 1;  // flat 10
  std::vector<int32_t> a = {0, 1, 2, 3}, b = {5, 6, 10, 11};
  DropOccludedMatches(pasted_a, pasted_b, &a, &b);
  EXPECT_EQ(a, (std::vector<int32_t>{0, 3}));
  EXPECT_EQ(b, (std::vector<int32_t>{5, 11}));
}

}  // namespace
}  // namespace don::training
