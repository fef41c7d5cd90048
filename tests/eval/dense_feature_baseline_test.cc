#include "core/eval/dense_feature_baseline.h"

#include <cmath>
#include <opencv2/imgproc.hpp>

#include "gtest/gtest.h"

namespace don::eval {
namespace {

// Blurred colour noise: texture at several scales, like a printed pattern.
cv::Mat TexturedImage(int width, int height, uint64_t seed) {
  cv::RNG rng(seed);
  cv::Mat fine(height, width, CV_8UC3), coarse(height / 8, width / 8, CV_8UC3);
  rng.fill(fine, cv::RNG::UNIFORM, 0, 255);
  rng.fill(coarse, cv::RNG::UNIFORM, 0, 255);
  cv::GaussianBlur(fine, fine, cv::Size(0, 0), 1.5);
  cv::resize(coarse, coarse, fine.size(), 0, 0, cv::INTER_CUBIC);
  cv::Mat image;
  cv::addWeighted(fine, 0.6, coarse, 0.4, 0, image);
  return image;
}

// B(u, v) = A(u - dx, v - dy): A's pixel (u, v) is at (u + dx, v + dy) in B.
cv::Mat Shifted(const cv::Mat& image, int dx, int dy) {
  cv::Mat shift = (cv::Mat_<double>(2, 3) << 1, 0, dx, 0, 1, dy), out;
  cv::warpAffine(image, out, shift, image.size(), cv::INTER_NEAREST, cv::BORDER_REFLECT_101);
  return out;
}

struct Case {
  FeatureKind kind;
  bool oriented;
};

class DenseFeatureShiftTest : public ::testing::TestWithParam<Case> {};

TEST_P(DenseFeatureShiftTest, FindsAKnownShiftOnTheGrid) {
  const cv::Mat a = TexturedImage(240, 180, 3);
  const int dx = 7, dy = -5;
  const cv::Mat b = Shifted(a, dx, dy);
  DenseFeatureOptions options;
  options.kind = GetParam().kind;
  options.oriented = GetParam().oriented;
  options.stride_px = 4;
  auto matcher = DenseFeatureMatcher::Create(options);
  ASSERT_TRUE(matcher.ok()) << matcher.status();
  // Queries whose true match lies on B's grid (offset 2, stride 4), away from the shifted border.
  std::vector<cv::Point2f> queries;
  for (int v = 30; v < 150; v += 24)
    for (int u = 35; u < 200; u += 28) {
      const int ub = 2 + 4 * ((u + dx) / 4), vb = 2 + 4 * ((v + dy) / 4);
      queries.emplace_back(static_cast<float>(ub - dx), static_cast<float>(vb - dy));
    }
  auto references = matcher->DescribeAt(a, queries);
  ASSERT_TRUE(references.ok()) << references.status();
  ASSERT_EQ(references->rows, static_cast<int>(queries.size()));
  auto grid = matcher->DescribeGrid(b);
  ASSERT_TRUE(grid.ok()) << grid.status();
  EXPECT_EQ(grid->cols, 60);
  EXPECT_EQ(grid->rows, 45);
  EXPECT_EQ(grid->descriptors.rows, 60 * 45);
  auto matches = matcher->Match(*references, *grid);
  ASSERT_TRUE(matches.ok()) << matches.status();
  ASSERT_EQ(matches->size(), queries.size());
  int exact = 0;
  for (size_t i = 0; i < queries.size(); ++i) {
    const cv::Point2d expected(queries[i].x + dx, queries[i].y + dy);
    const auto& m = (*matches)[i];
    if (cv::norm(m.pixel - expected) < 1e-9) {
      ++exact;
      // Identical patches give identical descriptors; with orientation, the angle image comes
      // from a DFT-based filter whose rounding differs slightly between positions (SIFT
      // descriptor entries are in 0..255, distances between different patches in the hundreds).
      EXPECT_NEAR(m.distance, 0, GetParam().oriented ? 5.0 : 1e-3);
    }
    ASSERT_EQ(m.distance_map.rows, grid->rows);
    ASSERT_EQ(m.distance_map.cols, grid->cols);
    double min_distance;
    cv::minMaxLoc(m.distance_map, &min_distance);
    EXPECT_FLOAT_EQ(static_cast<float>(min_distance), m.distance);
  }
  EXPECT_GE(exact, static_cast<int>(0.9 * queries.size())) << exact << " of " << queries.size();
}

INSTANTIATE_TEST_SUITE_P(SiftAndOrb, DenseFeatureShiftTest,
                         ::testing::Values(Case{FeatureKind::kSift, false},
                                           Case{FeatureKind::kOrb, false},
                                           Case{FeatureKind::kSift, true},
                                           Case{FeatureKind::kOrb, true}));

TEST(DenseFeatureTest, OrientedDescriptorsSurviveARotation) {
  // B is A rotated by 90 degrees: upright descriptors fail, oriented ones mostly match.
  const cv::Mat a = TexturedImage(200, 200, 9);
  cv::Mat b;
  cv::rotate(a, b, cv::ROTATE_90_CLOCKWISE);  // A's (u, v) -> B's (199 - v, u)
  std::vector<cv::Point2f> queries;
  for (int v = 40; v <= 160; v += 20)
    for (int u = 40; u <= 160; u += 20) {
      // True matches on the stride-2 grid (offset 1): 199 - v and u odd.
      queries.emplace_back(static_cast<float>(u + 1), static_cast<float>(v));
    }
  auto count_exact = [&](bool oriented) {
    DenseFeatureOptions options;
    options.kind = FeatureKind::kSift;
    options.oriented = oriented;
    options.stride_px = 2;
    auto matcher = DenseFeatureMatcher::Create(options).value();
    const cv::Mat references = matcher.DescribeAt(a, queries).value();
    const auto matches = matcher.Match(references, matcher.DescribeGrid(b).value()).value();
    int exact = 0;
    for (size_t i = 0; i < queries.size(); ++i) {
      const cv::Point2d expected(199 - queries[i].y, queries[i].x);
      exact += cv::norm(matches[i].pixel - expected) <= 2.0;
    }
    return exact;
  };
  const int upright = count_exact(false), oriented = count_exact(true);
  EXPECT_GE(oriented, static_cast<int>(0.7 * queries.size())) << oriented;
  EXPECT_LT(upright, static_cast<int>(0.3 * queries.size())) << upright;
}

TEST(DenseFeatureTest, IntensityCentroidAnglesOfRamps) {
  cv::Mat right(64, 64, CV_8UC1), down(64, 64, CV_8UC1);
  for (int v = 0; v < 64; ++v)
    for (int u = 0; u < 64; ++u) {
      right.at<uint8_t>(v, u) = static_cast<uint8_t>(3 * u);
      down.at<uint8_t>(v, u) = static_cast<uint8_t>(3 * v);
    }
  const cv::Mat a_right = IntensityCentroidAngles(right), a_down = IntensityCentroidAngles(down);
  // Brighter to the right: angle 0 (or 360); brighter downwards: 90 degrees (y down).
  const float r = a_right.at<float>(32, 32);
  EXPECT_LT(std::min(r, 360.f - r), 1.f) << r;
  EXPECT_NEAR(a_down.at<float>(32, 32), 90.f, 1.f);
}

TEST(DenseFeatureTest, RejectsBadInput) {
  DenseFeatureOptions options;
  options.stride_px = 0;
  EXPECT_EQ(DenseFeatureMatcher::Create(options).status().code(),
            absl::StatusCode::kInvalidArgument);
  options.stride_px = 4;
  auto matcher = DenseFeatureMatcher::Create(options).value();
  EXPECT_EQ(matcher.Name(), "SIFT dense s4");
  const cv::Mat gray(20, 20, CV_8UC1, cv::Scalar(0));
  EXPECT_EQ(matcher.DescribeGrid(gray).status().code(), absl::StatusCode::kInvalidArgument);
  const cv::Mat rgb(20, 20, CV_8UC3, cv::Scalar(0));
  EXPECT_EQ(matcher.DescribeAt(rgb, {{25.f, 3.f}}).status().code(),
            absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace don::eval
