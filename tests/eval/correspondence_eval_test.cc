#include "core/eval/correspondence_eval.h"

#include <cmath>
#include <filesystem>
#include <opencv2/imgcodecs.hpp>

#include "gtest/gtest.h"
#include "tests/training/test_scenes.h"

namespace don::eval {
namespace {
namespace fs = std::filesystem;

// Descriptor image f(u, v) = (u + dx, v + dy, 1): a known, injective function of the pixel.
cv::Mat CoordinateDescriptors(int width, int height, float dx = 0, float dy = 0) {
  cv::Mat d(height, width, CV_32FC3);
  for (int v = 0; v < height; ++v)
    for (int u = 0; u < width; ++u) d.at<cv::Vec3f>(v, u) = cv::Vec3f(u + dx, v + dy, 1.f);
  return d;
}

TEST(MatchDescriptorImagesTest, IdenticalCoordinateDescriptorsMatchExactly) {
  const cv::Mat d = CoordinateDescriptors(64, 48);
  const cv::Mat mask(48, 64, CV_8UC1, cv::Scalar(1));
  auto result = MatchDescriptorImages(d, d, mask, 1.0, {17, 23}, {17, 23});
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->found_b, cv::Point2d(17, 23));
  EXPECT_DOUBLE_EQ(result->fraction_closer, 0);
  EXPECT_FLOAT_EQ(result->distance_map.at<float>(23, 20), 3.f);
}

TEST(MatchDescriptorImagesTest, ShiftedDescriptorsGiveTheKnownError) {
  // B's descriptor at (u, v) equals A's at (u - 5, v + 3): A's (17, 23) is found at (22, 20).
  const cv::Mat a = CoordinateDescriptors(64, 48), b = CoordinateDescriptors(64, 48, -5, 3);
  const cv::Mat mask(48, 64, CV_8UC1, cv::Scalar(1));
  auto result = MatchDescriptorImages(a, b, mask, 1.0, {17, 23}, {25, 24});
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->found_b, cv::Point2d(22, 20));
  // The claimed true match is 5 px from the best match (3-4-5): every pixel at distance < 5 from
  // (22, 20) is closer: the 69 lattice points with x^2 + y^2 < 25, all inside the image.
  EXPECT_DOUBLE_EQ(result->fraction_closer, 69.0 / (64 * 48));
  // Only masked pixels count.
  cv::Mat half = mask.clone();
  half.colRange(0, 22).setTo(0);  // keeps u >= 22: x in 0..4 of the disc, 39 points
  result = MatchDescriptorImages(a, b, half, 1.0, {17, 23}, {25, 24});
  ASSERT_TRUE(result.ok());
  EXPECT_DOUBLE_EQ(result->fraction_closer, 39.0 / cv::countNonZero(half));
}

TEST(MatchDescriptorImagesTest, LowResolutionDescriptorsMapByPixelCentres) {
  // Descriptors at half resolution: full (10, 10) -> (round(4.75), round(4.75)) = (5, 5), found
  // at (5, 5) -> full (10.5, 10.5).
  const cv::Mat d = CoordinateDescriptors(32, 24);
  const cv::Mat mask(24, 32, CV_8UC1, cv::Scalar(1));
  auto result = MatchDescriptorImages(d, d, mask, 0.5, {10, 10}, {10, 10});
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->found_b, cv::Point2d(10.5, 10.5));
  EXPECT_EQ(MatchDescriptorImages(d, d, cv::Mat(), 0.5, {10, 10}, {10, 10}).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(CorrespondenceEvalTest, EvaluatesModelsAndBaselinesOnGroundTruthPairs) {
  const fs::path root = fs::temp_directory_path() / ("don_eval_test_" + std::to_string(getpid()));
  fs::remove_all(root);
  const auto scenes = training::testing::MakeProcessedScenes(root, 2, 0.25, 2.0);
  ASSERT_EQ(scenes.size(), 2u);
  model::ModelConfig config;
  config.backbone = model::Backbone::kResNet18;
  config.descriptor_dim = 3;
  auto untrained = model::DescriptorModel::Create(config);
  ASSERT_TRUE(untrained.ok()) << untrained.status();
  EvalOptions options;
  options.pairs = 4;
  options.queries_per_pair = 10;
  DenseFeatureOptions sift, orb;
  orb.kind = FeatureKind::kOrb;
  options.feature_baselines = {sift, orb};
  options.heatmap_queries = 1;
  options.descriptor_frames = 2;
  auto report = EvaluateCorrespondences({{"untrained", untrained->get(), 80}}, scenes, options);
  ASSERT_TRUE(report.ok()) << report.status();
  EXPECT_EQ(report->pairs, 4);
  EXPECT_GT(report->queries, 12);
  ASSERT_EQ(report->methods.size(), 5u);  // the model, SIFT, ORB and two trivial baselines
  EXPECT_EQ(report->methods[1].method, "SIFT dense s4");
  EXPECT_EQ(report->methods[2].method, "ORB dense s4");
  for (const auto& m : report->methods) {
    EXPECT_EQ(static_cast<int>(m.errors_px.size()), report->queries) << m.method;
    EXPECT_EQ(static_cast<int>(m.errors_3d_m.size()), report->queries) << m.method;
    EXPECT_GE(m.Median(), 0);
    EXPECT_TRUE(std::isnan(m.WrongObjectFraction())) << "one object per scene";
  }
  // The mask centre of a box lies on the box: every match on the object, a finite 3D error.
  EXPECT_DOUBLE_EQ(report->methods[3].OffObjectFraction(), 0);
  EXPECT_GT(report->methods[3].Median3dM(), 0);
  for (size_t m = 0; m < 3; ++m) {
    EXPECT_EQ(report->methods[m].fraction_closer.size(), report->methods[m].errors_px.size());
  }
  EXPECT_NE(report->ResultLine().find("RESULT pairs=4"), std::string::npos);
  EXPECT_NE(report->ResultLine().find("SIFT_dense_s4_median3d_mm="), std::string::npos);
  const std::string json = report->Json();
  EXPECT_NE(json.find("\"baseline mask centre\""), std::string::npos);
  EXPECT_NE(json.find("\"wrong_object_fraction\": null"), std::string::npos);
  EXPECT_EQ(json.find("nan"), std::string::npos) << "JSON has no NaN";
  // Figures: one heatmap, one descriptor sheet; WritePlots adds the CDF.
  ASSERT_EQ(report->figures.size(), 2u);
  EXPECT_EQ(report->figures[0].name, "heatmap_00.png");
  EXPECT_EQ(report->figures[1].name, "descriptors.png");
  auto written = WritePlots(*report, root / "plots");
  ASSERT_TRUE(written.ok()) << written.status();
  ASSERT_EQ(written->size(), 3u);
  for (const auto& path : *written) EXPECT_FALSE(cv::imread(path.string()).empty()) << path;
  // An unknown object is a clear error.
  options.object = "no_such_object";
  EXPECT_EQ(EvaluateCorrespondences({}, scenes, options).status().code(),
            absl::StatusCode::kInvalidArgument);
  fs::remove_all(root);
}

}  // namespace
}  // namespace don::eval
