#include "core/eval/descriptor_scatter.h"

#include <cmath>

#include "gtest/gtest.h"

namespace don::eval {
namespace {

ScatterGroup Group(const std::string& label, const std::vector<std::vector<float>>& rows,
                   bool background = false) {
  ScatterGroup g;
  g.label = label;
  g.background = background;
  g.descriptors = cv::Mat(static_cast<int>(rows.size()), static_cast<int>(rows[0].size()), CV_32F);
  for (size_t r = 0; r < rows.size(); ++r) {
    for (size_t k = 0; k < rows[r].size(); ++k) g.descriptors.at<float>(r, k) = rows[r][k];
  }
  return g;
}

TEST(DescriptorScatterTest, SeparatedClustersAgreeFully) {
  const auto [agree, chance] = NearestNeighbourAgreement(
      {Group("a", {{0, 0}, {0.1f, 0}, {0, 0.1f}}), Group("b", {{5, 5}, {5.1f, 5}, {5, 5.1f}})});
  EXPECT_DOUBLE_EQ(agree, 1.0);
  EXPECT_DOUBLE_EQ(chance, 0.5);
}

TEST(DescriptorScatterTest, InterleavedObjectsDisagree) {
  // On a line: a at 0, 2, 4; b at 1, 3, 5. Every nearest neighbour (distance 1) is the other
  // object; ties between left and right go to the first found, which is also the other object.
  const auto [agree, chance] = NearestNeighbourAgreement(
      {Group("a", {{0}, {2}, {4}}), Group("b", {{1}, {3}, {5}})});
  EXPECT_DOUBLE_EQ(agree, 0.0);
  EXPECT_DOUBLE_EQ(chance, 0.5);
}

TEST(DescriptorScatterTest, BackgroundIsLeftOutAndChanceFollowsShares) {
  // a: 3 samples, b: 1 sample next to a's cluster, so b's nearest is in a (disagree) and a's
  // stay within a. The background sits on top of b but does not count.
  const auto [agree, chance] = NearestNeighbourAgreement(
      {Group("a", {{0, 0}, {0.1f, 0}, {0.2f, 0}}), Group("b", {{0.35f, 0}}),
       Group("background", {{0.35f, 0}, {0.36f, 0}}, true)});
  EXPECT_DOUBLE_EQ(agree, 0.75);
  EXPECT_DOUBLE_EQ(chance, 0.75 * 0.75 + 0.25 * 0.25);
  const auto [none, none_chance] = NearestNeighbourAgreement({Group("a", {{0, 0}})});
  EXPECT_TRUE(std::isnan(none));
  EXPECT_TRUE(std::isnan(none_chance));
}

TEST(DescriptorScatterTest, NeighboursFromTheSameFrameAreLeftOut) {
  // Each object has two nearly equal samples in one frame; across frames the nearest sample is
  // always the other object.
  ScatterGroup a = Group("a", {{0, 0}, {0.01f, 0}, {5, 5}});
  ScatterGroup b = Group("b", {{0.025f, 0}, {5.01f, 5}});
  EXPECT_DOUBLE_EQ(NearestNeighbourAgreement({a, b}).first, 0.4);  // rows only leave themselves out
  a.frame_ids = {0, 0, 1};
  b.frame_ids = {2, 2};
  EXPECT_DOUBLE_EQ(NearestNeighbourAgreement({a, b}).first, 0.0);
}

TEST(DescriptorScatterTest, DrawsEachGroupInItsColour) {
  DescriptorScatter scatter;
  scatter.dim = 2;
  scatter.groups = {Group("a", {{0, 0}, {0.05f, 0.05f}}), Group("b", {{1, 1}, {0.95f, 1}})};
  const cv::Mat image = DrawDescriptorScatter(scatter, "two objects");
  ASSERT_EQ(image.type(), CV_8UC3);
  // The first palette colour (BGR 180,119,31) appears near the lower left of the plot area and
  // the second (14,127,255) near the upper right.
  auto count = [&](cv::Vec3b colour, cv::Rect roi) {
    int n = 0;
    for (int v = roi.y; v < roi.y + roi.height; ++v)
      for (int u = roi.x; u < roi.x + roi.width; ++u) n += image.at<cv::Vec3b>(v, u) == colour;
    return n;
  };
  const cv::Rect lower_left(70, 60 + 300, 300, 300), upper_right(70 + 300, 60, 300, 300);
  EXPECT_GT(count({180, 119, 31}, lower_left), 0);
  EXPECT_EQ(count({180, 119, 31}, upper_right), 0);
  EXPECT_GT(count({14, 127, 255}, upper_right), 0);
  EXPECT_EQ(count({14, 127, 255}, lower_left), 0);
}

}  // namespace
}  // namespace don::eval
