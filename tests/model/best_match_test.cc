#include "core/model/best_match.h"

#include <cmath>
#include <limits>

#include "gtest/gtest.h"

namespace don::model {
namespace {

// A 4x3 (W x H) D=2 descriptor image with descriptor (u, 10 v) at pixel (u, v).
cv::Mat GridDescriptors() {
  cv::Mat descriptors(3, 4, CV_32FC2);
  for (int v = 0; v < 3; ++v) {
    for (int u = 0; u < 4; ++u) descriptors.at<cv::Vec2f>(v, u) = cv::Vec2f(u, 10.0f * v);
  }
  return descriptors;
}

TEST(BestMatchTest, FindsExactMatchWithZeroDistance) {
  const auto match = FindBestMatch(GridDescriptors(), {2.0f, 10.0f});
  ASSERT_TRUE(match.ok()) << match.status();
  EXPECT_EQ(match->u, 2);
  EXPECT_EQ(match->v, 1);
  EXPECT_FLOAT_EQ(match->distance, 0.0f);
}

TEST(BestMatchTest, DistanceMapHoldsEuclideanDistances) {
  // Reference (0.5, 4): pixel (0, 0) -> sqrt(0.25 + 16), pixel (3, 2) -> sqrt(6.25 + 256).
  const auto match = FindBestMatch(GridDescriptors(), {0.5f, 4.0f});
  ASSERT_TRUE(match.ok()) << match.status();
  ASSERT_EQ(match->distance_map.type(), CV_32FC1);
  ASSERT_EQ(match->distance_map.size(), cv::Size(4, 3));
  EXPECT_NEAR(match->distance_map.at<float>(0, 0), std::sqrt(16.25f), 1e-5);
  EXPECT_NEAR(match->distance_map.at<float>(2, 3), std::sqrt(262.25f), 1e-4);
  // (0, 0) and (1, 0) tie at sqrt(16.25); the first in row-major order wins.
  EXPECT_EQ(match->u, 0);
  EXPECT_EQ(match->v, 0);
  EXPECT_NEAR(match->distance, std::sqrt(16.25f), 1e-5);
}

TEST(BestMatchTest, MaskRestrictsCandidates) {
  MatchOptions options;
  options.mask = cv::Mat::zeros(3, 4, CV_8UC1);
  options.mask.at<uint8_t>(2, 3) = 1;  // only pixel (3, 2)
  const auto match = FindBestMatch(GridDescriptors(), {0.0f, 0.0f}, options);
  ASSERT_TRUE(match.ok()) << match.status();
  EXPECT_EQ(match->u, 3);
  EXPECT_EQ(match->v, 2);
  EXPECT_NEAR(match->distance, std::sqrt(9.0f + 400.0f), 1e-4);
  EXPECT_EQ(match->distance_map.at<float>(0, 0), std::numeric_limits<float>::infinity());
}

TEST(BestMatchTest, ManyReferencesInOnePass) {
  MatchOptions options;
  options.with_distance_map = false;
  const auto matches =
      FindBestMatches(GridDescriptors(), {{3.0f, 20.0f}, {0.9f, 0.2f}, {1.2f, 11.0f}}, options);
  ASSERT_TRUE(matches.ok()) << matches.status();
  ASSERT_EQ(matches->size(), 3u);
  EXPECT_EQ((*matches)[0].u, 3);
  EXPECT_EQ((*matches)[0].v, 2);
  EXPECT_EQ((*matches)[1].u, 1);
  EXPECT_EQ((*matches)[1].v, 0);
  EXPECT_EQ((*matches)[2].u, 1);
  EXPECT_EQ((*matches)[2].v, 1);
  EXPECT_NEAR((*matches)[2].distance, std::sqrt(0.04f + 1.0f), 1e-5);
  EXPECT_TRUE((*matches)[0].distance_map.empty());
}

TEST(BestMatchTest, RejectsBadInputsNamingValues) {
  const cv::Mat descriptors = GridDescriptors();
  auto wrong_size = FindBestMatch(descriptors, {1.0f, 2.0f, 3.0f});
  ASSERT_FALSE(wrong_size.ok());
  EXPECT_EQ(wrong_size.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(wrong_size.status().message().find("size 3"), std::string::npos);

  MatchOptions empty_mask;
  empty_mask.mask = cv::Mat::zeros(3, 4, CV_8UC1);
  EXPECT_EQ(FindBestMatch(descriptors, {1.0f, 2.0f}, empty_mask).status().code(),
            absl::StatusCode::kInvalidArgument);
  MatchOptions bad_mask;
  bad_mask.mask = cv::Mat::ones(2, 4, CV_8UC1);
  EXPECT_EQ(FindBestMatch(descriptors, {1.0f, 2.0f}, bad_mask).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(FindBestMatch(cv::Mat(), {1.0f}).status().code(), absl::StatusCode::kInvalidArgument);

  auto outside = DescriptorAt(descriptors, 4, 0);
  ASSERT_FALSE(outside.ok());
  EXPECT_NE(outside.status().message().find("pixel (4, 0) outside 4x3"), std::string::npos)
      << outside.status();
  auto inside = DescriptorAt(descriptors, 3, 2);
  ASSERT_TRUE(inside.ok());
  EXPECT_EQ(*inside, (std::vector<float>{3.0f, 20.0f}));
}

TEST(BestMatchTest, RejectsANonFiniteReferenceQuotingTheValueAndItsIndex) {
  const cv::Mat descriptors = GridDescriptors();
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const float infinity = std::numeric_limits<float>::infinity();
  const auto with_nan = FindBestMatch(descriptors, {1.0f, nan});
  EXPECT_EQ(with_nan.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(with_nan.status().message().find("value [1] of 2 is nan"), std::string::npos)
      << with_nan.status();
  const auto with_infinity = FindSubpixelMatch(descriptors, {-infinity, 0.0f}, 1.0);
  EXPECT_EQ(with_infinity.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(with_infinity.status().message().find("value [0] of 2 is -inf"), std::string::npos)
      << with_infinity.status();
  const auto second = FindBestMatches(descriptors, {{1.0f, 2.0f}, {infinity, 2.0f}});
  EXPECT_NE(second.status().message().find("reference descriptor 1"), std::string::npos)
      << second.status();
  EXPECT_TRUE(CheckDescriptorFinite({0.0f, -3.5f, 1e30f}).ok());
}

// A descriptor field linear in position (d = 0.1 * (u, v)): bilinear interpolation is exact, and
// the squared distance to a reference is an exact paraboloid, so refinement recovers the
// reference's sub-pixel position.
TEST(BestMatchTest, SubpixelDescriptorAndRefinementRecoverALinearField) {
  cv::Mat descriptors(12, 16, CV_32FC2);
  for (int v = 0; v < descriptors.rows; ++v)
    for (int u = 0; u < descriptors.cols; ++u) descriptors.at<cv::Vec2f>(v, u) = {0.1f * u, 0.1f * v};
  auto reference = DescriptorAtSubpixel(descriptors, 3.3, 4.7);
  ASSERT_TRUE(reference.ok()) << reference.status();
  EXPECT_NEAR((*reference)[0], 0.33f, 1e-6);
  EXPECT_NEAR((*reference)[1], 0.47f, 1e-6);
  auto best = FindBestMatch(descriptors, *reference);
  ASSERT_TRUE(best.ok());
  EXPECT_EQ(best->u, 3);
  EXPECT_EQ(best->v, 5);
  const cv::Point2d refined = RefineSubpixel(best->distance_map, best->u, best->v);
  EXPECT_NEAR(refined.x, 3.3, 1e-4);
  EXPECT_NEAR(refined.y, 4.7, 1e-4);
  // At the border, and next to a masked (infinite) pixel, that axis is left as it is.
  cv::Mat map = best->distance_map.clone();
  EXPECT_EQ(RefineSubpixel(map, 0, 5).x, 0.0);
  map.at<float>(5, 2) = std::numeric_limits<float>::infinity();
  EXPECT_EQ(RefineSubpixel(map, 3, 5).x, 3.0);
  EXPECT_NEAR(RefineSubpixel(map, 3, 5).y, 4.7, 1e-4);
  // Off the image: an error naming the point.
  auto outside = DescriptorAtSubpixel(descriptors, 15.6, 2.0);
  EXPECT_EQ(outside.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(outside.status().message().find("15.6"), std::string::npos) << outside.status();
  EXPECT_TRUE(DescriptorAtSubpixel(descriptors, 15.5, -0.5).ok());
}

TEST(BestMatchTest, SubpixelMatchSearchesOnlyUnderAFullResolutionMask) {
  // Descriptor image 16x12 of a 64x48 image (scale 1/4); descriptor (0.1 u, 0.1 v).
  cv::Mat descriptors(12, 16, CV_32FC2);
  for (int v = 0; v < descriptors.rows; ++v)
    for (int u = 0; u < descriptors.cols; ++u) descriptors.at<cv::Vec2f>(v, u) = {0.1f * u, 0.1f * v};
  const std::vector<float> reference = {0.3f, 0.5f};  // descriptor pixel (3, 5)
  auto free = FindSubpixelMatch(descriptors, reference, 0.25);
  ASSERT_TRUE(free.ok()) << free.status();
  EXPECT_NEAR(free->uv.x, 13.5, 1e-3);  // (3 + 0.5) * 4 - 0.5
  EXPECT_NEAR(free->uv.y, 21.5, 1e-3);
  // Only the full-resolution columns 40..63 are allowed: the best is descriptor column 10.
  cv::Mat mask(48, 64, CV_8UC1, cv::Scalar(0));
  mask.colRange(40, 64).setTo(1);
  auto masked = FindSubpixelMatch(descriptors, reference, 0.25, mask);
  ASSERT_TRUE(masked.ok()) << masked.status();
  EXPECT_NEAR(masked->uv.x, 41.5, 1e-3);  // (10 + 0.5) * 4 - 0.5, left at its masked border
  EXPECT_NEAR(masked->uv.y, 21.5, 1e-3);
  EXPECT_NEAR(masked->distance, 0.7f, 1e-5);
  // A cell only a quarter inside the mask is not a candidate while others are more inside...
  mask.setTo(0);
  mask.colRange(41, 64).setTo(1);  // column 10 covers 40..43: three quarters inside
  mask.colRange(39, 40).setTo(1);  // column 9 covers 36..39: a quarter inside
  masked = FindSubpixelMatch(descriptors, reference, 0.25, mask);
  ASSERT_TRUE(masked.ok());
  EXPECT_NEAR(masked->uv.x, 41.5, 1e-3);
  // ... but a mask of a few pixels still finds their cells.
  mask.setTo(0);
  mask.at<uint8_t>(30, 5) = 1;  // descriptor pixel (1, 7)
  masked = FindSubpixelMatch(descriptors, reference, 0.25, mask);
  ASSERT_TRUE(masked.ok());
  EXPECT_NEAR(masked->uv.x, 5.5, 1e-3);
  EXPECT_NEAR(masked->uv.y, 29.5, 1e-3);
  // Bad masks: empty of pixels, of another size or type.
  mask.setTo(0);
  EXPECT_EQ(FindSubpixelMatch(descriptors, reference, 0.25, mask).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(FindSubpixelMatch(descriptors, reference, 0.25, cv::Mat(30, 64, CV_8UC1, cv::Scalar(1)))
                .status()
                .code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(FindSubpixelMatch(descriptors, reference, 0.25, cv::Mat(48, 64, CV_32FC1, cv::Scalar(1)))
                .status()
                .code(),
            absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace don::model
