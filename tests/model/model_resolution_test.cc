#include "core/model/model_resolution.h"

#include "core/model/best_match.h"
#include "gtest/gtest.h"
#include "opencv2/imgproc.hpp"

namespace don::model {
namespace {

// A stand-in network: descriptor (R, G) of every pixel, so what it was given can be read back.
absl::StatusOr<cv::Mat> RedGreen(const cv::Mat& rgb, cv::Size* seen) {
  *seen = rgb.size();
  cv::Mat descriptors(rgb.size(), CV_32FC2);
  for (int v = 0; v < rgb.rows; ++v) {
    for (int u = 0; u < rgb.cols; ++u) {
      const cv::Vec3b p = rgb.at<cv::Vec3b>(v, u);
      descriptors.at<cv::Vec2f>(v, u) = cv::Vec2f(p[0], p[1]);
    }
  }
  return descriptors;
}

// R = u and G = v, scaled to 0..255.
cv::Mat Ramp(int width, int height) {
  cv::Mat rgb(height, width, CV_8UC3);
  for (int v = 0; v < height; ++v) {
    for (int u = 0; u < width; ++u) {
      rgb.at<cv::Vec3b>(v, u) = cv::Vec3b(u * 255 / (width - 1), v * 255 / (height - 1), 7);
    }
  }
  return rgb;
}

TEST(ModelResolutionTest, SizeIsTheModelWidthWithTheImageAspectRatio) {
  EXPECT_EQ(DescriptorImageSize({640, 480}, 160), cv::Size(160, 120));
  EXPECT_EQ(DescriptorImageSize({640, 360}, 320), cv::Size(320, 180));
  EXPECT_EQ(DescriptorImageSize({100, 75}, 64), cv::Size(64, 48));  // 48.0
  EXPECT_EQ(DescriptorImageSize({64, 48}, 64), cv::Size(64, 48));
  EXPECT_EQ(DescriptorImageSize({80, 60}, 0), cv::Size(80, 60));  // unknown width: as it is
}

TEST(ModelResolutionTest, AFullFrameIsDescribedLikeTheSameFrameSentAtModelSize) {
  const cv::Mat frame = Ramp(640, 480);
  cv::Size seen;
  auto describe = [&](const cv::Mat& rgb) { return RedGreen(rgb, &seen); };
  auto full = DescribeAtModelWidth(describe, frame, 160);
  ASSERT_TRUE(full.ok()) << full.status();
  EXPECT_EQ(seen, cv::Size(160, 120));
  EXPECT_DOUBLE_EQ(full->scale, 0.25);
  ASSERT_EQ(full->descriptors.size(), cv::Size(160, 120));

  // The client-side route: resize to the model's size (area interpolation), then describe.
  cv::Mat small;
  cv::resize(frame, small, cv::Size(160, 120), 0, 0, cv::INTER_AREA);
  auto model_size = DescribeAtModelWidth(describe, small, 160);
  ASSERT_TRUE(model_size.ok());
  EXPECT_DOUBLE_EQ(model_size->scale, 1.0);
  EXPECT_EQ(cv::norm(full->descriptors, model_size->descriptors, cv::NORM_INF), 0.0);
}

TEST(ModelResolutionTest, EnlargesSmallImagesAndChecksTheType) {
  cv::Size seen;
  auto describe = [&](const cv::Mat& rgb) { return RedGreen(rgb, &seen); };
  auto enlarged = DescribeAtModelWidth(describe, Ramp(32, 24), 64);
  ASSERT_TRUE(enlarged.ok());
  EXPECT_EQ(seen, cv::Size(64, 48));
  EXPECT_DOUBLE_EQ(enlarged->scale, 2.0);
  EXPECT_EQ(DescribeAtModelWidth(describe, cv::Mat(), 64).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(DescribeAtModelWidth(describe, cv::Mat(8, 8, CV_8UC1), 64).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(ModelResolutionTest, InputsMayHaveFourTimesTheTrainingPixelsNamingBothNumbersPastIt) {
  EXPECT_EQ(MaxInputPixels(320, 4), 640 * 480);
  EXPECT_EQ(MaxInputPixels(64, 4), 4 * 64 * 48);
  EXPECT_EQ(MaxInputPixels(160, 1), 160 * 120);
  EXPECT_EQ(MaxInputPixels(0, 4), 4 * 640 * 480);  // unknown: the DON camera's 640
  EXPECT_TRUE(CheckInputPixels(640, 480, 320, 4, "image").ok());
  EXPECT_TRUE(CheckInputPixels(480, 640, 320, 4, "image").ok());  // pixels, not sides
  const absl::Status over = CheckInputPixels(4096, 4096, 320, 4, "targets[0].image");
  EXPECT_EQ(over.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(over.message().find("targets[0].image: a 4096x4096 image has 16777216 pixels, more "
                                "than the 307200 this model accepts (4 x its 320x240"),
            std::string::npos)
      << over;
  EXPECT_FALSE(CheckInputPixels(641, 480, 320, 4, "image").ok());
  EXPECT_NE(CheckInputPixels(4096, 4096, 0, 4, "image").message().find("unknown"),
            std::string::npos);
}

TEST(ModelResolutionTest, DescriptorPixelCentresMapBackToInputPixels) {
  // Descriptor pixel 0 of a 4x downscale covers input pixels 0..3: its centre is input 1.5.
  EXPECT_EQ(InputPixelOfDescriptorPixel(0, 0, 0.25, {640, 480}), cv::Point(2, 2));
  EXPECT_EQ(InputPixelOfDescriptorPixel(159, 119, 0.25, {640, 480}), cv::Point(638, 478));
  EXPECT_EQ(InputPixelOfDescriptorPixel(10, 20, 1.0, {64, 48}), cv::Point(10, 20));
  // Round trip with best_match.h: the descriptor at that input pixel is the descriptor pixel's
  // interpolated at 1/8 px from the descriptor pixel's centre.
  cv::Mat descriptors(3, 4, CV_32FC1);
  for (int i = 0; i < 12; ++i) descriptors.at<float>(i / 4, i % 4) = 100.0f * i;
  auto at = DescriptorAtFullResolutionPixel(descriptors, 6, 6, 0.25);  // (1.125, 1.125)
  ASSERT_TRUE(at.ok());
  EXPECT_NEAR((*at)[0], 100.0f * (4 * 1.125f + 1.125f), 1e-3);  // bilinear of a linear ramp
  EXPECT_EQ(InputPixelOfDescriptorPixel(1, 1, 0.25, {16, 12}), cv::Point(6, 6));
}

}  // namespace
}  // namespace don::model
