#include "core/eval/plots.h"

#include <cmath>

#include "gtest/gtest.h"

namespace don::eval {
namespace {

int CountColour(const cv::Mat& bgr, const cv::Vec3b& colour) {
  int count = 0;
  for (int r = 0; r < bgr.rows; ++r)
    for (int c = 0; c < bgr.cols; ++c) count += bgr.at<cv::Vec3b>(r, c) == colour;
  return count;
}

TEST(CdfPlotTest, DrawsEachCurveInItsColour) {
  // Curve 0: every error 0 -> a horizontal line at fraction 1 across the whole axis.
  // Curve 1: errors uniform on [0, 0.5] -> a diagonal.
  CdfCurve perfect{"perfect", std::vector<double>(50, 0.0)};
  CdfCurve uniform{"uniform", {}};
  for (int i = 1; i <= 100; ++i) uniform.normalized_errors.push_back(0.005 * i);
  const cv::Mat plot = DrawCdfPlot({perfect, uniform}, "test");
  ASSERT_EQ(plot.type(), CV_8UC3);
  EXPECT_EQ(plot.cols, 90 + 640 + 360);
  EXPECT_EQ(plot.rows, 60 + 480 + 80);
  const cv::Vec3b blue(180, 119, 31), orange(14, 127, 255);  // palette entries 0 and 1 (BGR)
  // The perfect curve runs along y = 1 (row 60) over the plot width.
  int on_top = 0;
  for (int c = 100; c < 720; ++c) on_top += plot.at<cv::Vec3b>(60, c) == blue;
  EXPECT_GT(on_top, 500);
  // The uniform curve passes through (0.25, 0.5): column 90 + 320, row 60 + 240.
  bool found = false;
  for (int dr = -2; dr <= 2; ++dr)
    for (int dc = -2; dc <= 2; ++dc) found |= plot.at<cv::Vec3b>(300 + dr, 410 + dc) == orange;
  EXPECT_TRUE(found);
  EXPECT_GT(CountColour(plot, orange), 600);
}

TEST(DescriptorColoringTest, ChannelsMapToRgbAndPcaFindsTheVaryingDirection) {
  // D = 3: channel 0 = u drives red, channel 1 = v drives green, channel 2 constant.
  cv::Mat three(20, 50, CV_32FC3);
  for (int v = 0; v < 20; ++v)
    for (int u = 0; u < 50; ++u) three.at<cv::Vec3f>(v, u) = cv::Vec3f(u, v, 1.f);
  const cv::Mat bgr = DescriptorColoring::Fit({three}).Render(three);
  ASSERT_EQ(bgr.size(), three.size());
  EXPECT_LT(bgr.at<cv::Vec3b>(10, 2)[2], 20);    // red low on the left
  EXPECT_GT(bgr.at<cv::Vec3b>(10, 47)[2], 235);  // red high on the right
  EXPECT_LT(bgr.at<cv::Vec3b>(1, 25)[1], 30);    // green low on top
  EXPECT_GT(bgr.at<cv::Vec3b>(18, 25)[1], 225);  // green high at the bottom
  // D = 6 where only one direction varies (along u): the first principal component follows u.
  cv::Mat six(20, 50, CV_32FC(6));
  for (int v = 0; v < 20; ++v)
    for (int u = 0; u < 50; ++u) {
      float* p = six.ptr<float>(v, u);
      for (int k = 0; k < 6; ++k) p[k] = (k == 0 || k == 3) ? 0.1f * u : 2.f;
    }
  const cv::Mat pca = DescriptorColoring::Fit({six}).Render(six);
  const int left = pca.at<cv::Vec3b>(10, 2)[2], right = pca.at<cv::Vec3b>(10, 47)[2];
  EXPECT_GT(std::abs(left - right), 200) << left << " vs " << right;  // sign of a PC is arbitrary
}

TEST(MatchHeatmapTest, MarksTrueAndFoundMatches) {
  const cv::Mat a(120, 160, CV_8UC3, cv::Scalar(40, 40, 40)), b = a.clone();
  cv::Mat distance(60, 80, CV_32F);  // half resolution, minimum at (20, 30) of B
  for (int v = 0; v < 60; ++v)
    for (int u = 0; u < 80; ++u) distance.at<float>(v, u) = std::hypot(u - 10.f, v - 15.f);
  const cv::Mat figure =
      DrawMatchHeatmap(a, {50, 60}, b, {100, 80}, {{"net", distance, {20, 30}}}, 160);
  ASSERT_EQ(figure.type(), CV_8UC3);
  EXPECT_EQ(figure.cols, 160 + 6 + 160);
  EXPECT_EQ(figure.rows, 30 + 120 + 26);
  // The white cross at the found pixel (20, 30) of the second panel, below the caption strip.
  EXPECT_EQ(figure.at<cv::Vec3b>(30 + 30, 166 + 20), cv::Vec3b(255, 255, 255));
  // The green circle (radius 8) around the true pixel (100, 80).
  EXPECT_EQ(figure.at<cv::Vec3b>(30 + 80, 166 + 108), cv::Vec3b(0, 255, 0));
  // The map is red near the minimum and blue far from it (JET colour map).
  const cv::Vec3b near = figure.at<cv::Vec3b>(30 + 30 + 12, 166 + 20);
  const cv::Vec3b far = figure.at<cv::Vec3b>(30 + 115, 166 + 155);
  EXPECT_GT(near[2], near[0]);
  EXPECT_GT(far[0], far[2]);
}

}  // namespace
}  // namespace don::eval
