#include "core/grasp/triangulation.h"

#include <random>

#include "core/grasp/depth_at_match.h"
#include "gtest/gtest.h"

namespace don::grasp {
namespace {

using geometry::PinholeCamera;
using geometry::RigidTransform;

const Eigen::Vector3d kTarget_W(0.62, 0.03, 0.05);

// A camera 0.5 m from the target at azimuth `azimuth_rad`, 45 degrees elevation, looking at it.
RigidTransform ViewAround(double azimuth_rad, const Eigen::Vector3d& target_W = kTarget_W) {
  const Eigen::Vector3d eye =
      target_W + 0.5 * Eigen::Vector3d(std::cos(azimuth_rad) * std::cos(M_PI / 4),
                                       std::sin(azimuth_rad) * std::cos(M_PI / 4),
                                       std::sin(M_PI / 4));
  return geometry::LookAt(eye, target_W);
}

TriangulationView MakeView(const RigidTransform& X_WC, const Eigen::Vector3d& seen_W,
                           bool with_depth, const Eigen::Vector2d& pixel_noise = {0, 0}) {
  TriangulationView view;
  view.camera = PinholeCamera::Carmine();
  view.X_WC = X_WC;
  view.uv = view.camera.Project(X_WC.inverse() * seen_W) + pixel_noise;
  if (with_depth) view.p_W_depth = seen_W;
  return view;
}

TEST(DepthAtMatchTest, TakesTheMinimumValidDepthInTheBox) {
  const PinholeCamera camera = PinholeCamera::Carmine();
  cv::Mat depth(camera.height(), camera.width(), CV_16UC1, cv::Scalar(0));
  // Match at (100, 50): the pixel itself is a hole, neighbours at 812 and 800 mm (min 800),
  // a pixel just outside the 5x5 box at 500 mm must be ignored.
  depth.at<uint16_t>(50, 101) = 812;
  depth.at<uint16_t>(52, 98) = 800;
  depth.at<uint16_t>(50, 103) = 500;
  RigidTransform X_WC = RigidTransform::Identity();
  X_WC.translation() = Eigen::Vector3d(1, 2, 3);
  auto point = DepthAtMatch(depth, camera, X_WC, {100, 50});
  ASSERT_TRUE(point.ok()) << point.status();
  EXPECT_DOUBLE_EQ(point->depth_m, 0.8);
  EXPECT_EQ(point->valid_pixels, 2);
  const Eigen::Vector3d expected_C((100 - camera.cx()) / camera.fx() * 0.8,
                                   (50 - camera.cy()) / camera.fy() * 0.8, 0.8);
  EXPECT_LT((point->p_C - expected_C).norm(), 1e-12);
  EXPECT_LT((point->p_W - (expected_C + Eigen::Vector3d(1, 2, 3))).norm(), 1e-12);
}

TEST(DepthAtMatchTest, ReportsInvalidDepthAndBadInput) {
  const PinholeCamera camera = PinholeCamera::Carmine();
  cv::Mat depth(camera.height(), camera.width(), CV_16UC1, cv::Scalar(0));
  depth.at<uint16_t>(10, 10) = 20;  // 2 cm: below the sensor range, invalid
  auto none = DepthAtMatch(depth, camera, RigidTransform::Identity(), {10, 10});
  EXPECT_EQ(none.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_NE(none.status().message().find("depth invalid"), std::string::npos);
  EXPECT_EQ(DepthAtMatch(depth, camera, RigidTransform::Identity(), {700, 12}).status().code(),
            absl::StatusCode::kInvalidArgument);
  cv::Mat wrong(camera.height(), camera.width(), CV_32FC1, cv::Scalar(1));
  EXPECT_EQ(DepthAtMatch(wrong, camera, RigidTransform::Identity(), {10, 10}).status().code(),
            absl::StatusCode::kInvalidArgument);
  // A match at the image corner uses the part of the box inside the image.
  depth.at<uint16_t>(0, 1) = 900;
  auto corner = DepthAtMatch(depth, camera, RigidTransform::Identity(), {0, 0});
  ASSERT_TRUE(corner.ok()) << corner.status();
  EXPECT_DOUBLE_EQ(corner->depth_m, 0.9);
}

TEST(TriangulationTest, ExactViewsRecoverThePoint) {
  std::vector<TriangulationView> views;
  for (int i = 0; i < 3; ++i) views.push_back(MakeView(ViewAround(i * 0.6), kTarget_W, false));
  auto point = Triangulate(views);
  ASSERT_TRUE(point.ok()) << point.status();
  EXPECT_LT((point->p_W - kTarget_W).norm(), 1e-6);
  EXPECT_EQ(point->inlier_views, (std::vector<int>{0, 1, 2}));
  EXPECT_TRUE(point->outlier_views.empty());
  EXPECT_GT(point->std_dev_m, 0);
  EXPECT_LT(point->std_dev_m, 0.01);
}

TEST(TriangulationTest, RejectsTwoGrossOutliersOfFive) {
  std::mt19937 rng(7);
  std::normal_distribution<double> pixel_noise(0.0, 1.0), depth_noise(0.0, 0.002);
  std::vector<TriangulationView> views;
  for (int i = 0; i < 5; ++i) {
    const RigidTransform X_WC = ViewAround(-1.0 + 0.5 * i);
    Eigen::Vector3d seen_W = kTarget_W;
    if (i == 1) seen_W += Eigen::Vector3d(0.08, -0.05, 0.0);   // matched another object
    if (i == 3) seen_W += Eigen::Vector3d(-0.04, 0.06, 0.03);  // matched the wrong part
    const Eigen::Vector3d ray = (seen_W - X_WC.translation()).normalized();
    TriangulationView view = MakeView(X_WC, seen_W, false, {pixel_noise(rng), pixel_noise(rng)});
    view.p_W_depth = seen_W + ray * depth_noise(rng);
    views.push_back(view);
  }
  for (auto loss : {TriangulationOptions::Loss::kCauchy, TriangulationOptions::Loss::kHuber}) {
    TriangulationOptions options;
    options.loss = loss;
    auto point = Triangulate(views, options);
    ASSERT_TRUE(point.ok()) << point.status();
    EXPECT_LT((point->p_W - kTarget_W).norm(), 0.002) << point->p_W.transpose();
    EXPECT_EQ(point->inlier_views, (std::vector<int>{0, 2, 4}));
    EXPECT_EQ(point->outlier_views, (std::vector<int>{1, 3}));
    EXPECT_GT(point->reprojection_error_px[1], options.max_reprojection_px);
    EXPECT_LT(point->std_dev_m, 0.005);
  }
}

TEST(TriangulationTest, OutliersWithoutDepthAreRejectedToo) {
  std::vector<TriangulationView> views;
  for (int i = 0; i < 5; ++i) {
    Eigen::Vector3d seen_W = kTarget_W;
    if (i == 0 || i == 4) seen_W += Eigen::Vector3d(0.0, 0.07, -0.04);
    views.push_back(MakeView(ViewAround(-1.0 + 0.5 * i), seen_W, false));
  }
  auto point = Triangulate(views);
  ASSERT_TRUE(point.ok()) << point.status();
  EXPECT_LT((point->p_W - kTarget_W).norm(), 0.002);
  EXPECT_EQ(point->outlier_views, (std::vector<int>{0, 4}));
}

TEST(TriangulationTest, OneViewWithDepthGivesThePointAndItsDepthUncertainty) {
  TriangulationView view = MakeView(ViewAround(0.3), kTarget_W, true);
  TriangulationOptions options;
  options.depth_sigma_m = 0.004;
  auto point = Triangulate({view}, options);
  ASSERT_TRUE(point.ok()) << point.status();
  EXPECT_LT((point->p_W - kTarget_W).norm(), 1e-6);
  // Along the optical axis the uncertainty is the depth sigma.
  const Eigen::Vector3d axis_W = view.X_WC.linear().col(2);
  EXPECT_NEAR(std::sqrt(axis_W.dot(point->covariance_W * axis_W)), 0.004, 2e-4);
}

TEST(TriangulationTest, DegenerateInputsAreClearErrors) {
  const TriangulationView lone = MakeView(ViewAround(0.0), kTarget_W, false);
  auto one = Triangulate({lone});
  EXPECT_EQ(one.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_NE(one.status().message().find("unobservable"), std::string::npos) << one.status();
  // Two views from (almost) the same place: parallel rays, no depth.
  TriangulationView twin = lone;
  twin.X_WC.translation() += Eigen::Vector3d(0.001, 0, 0);
  twin.uv = twin.camera.Project(twin.X_WC.inverse() * kTarget_W);
  EXPECT_EQ(Triangulate({lone, twin}).status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(Triangulate({}).status().code(), absl::StatusCode::kInvalidArgument);
  TriangulationView outside = lone;
  outside.uv = {700, 12};
  EXPECT_EQ(Triangulate({outside}).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace don::grasp
