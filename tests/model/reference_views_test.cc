#include "core/model/reference_views.h"

#include <cmath>

#include "gtest/gtest.h"

namespace don::model {
namespace {

// Views of the table plane z = 0 from 0.5 m up, each camera shifted along x and looking straight
// down. Every view's "descriptor" at a pixel is the world (x, y) of the plane point it sees plus
// the view's own bias (k, 0): an average over views k of one point is (x + mean k, y).
struct PlaneViews {
  geometry::PinholeCamera camera = geometry::PinholeCamera::Carmine();
  std::vector<ReferenceView> views;
  std::vector<cv::Mat> descriptors;

  explicit PlaneViews(int count) {
    geometry::PinholeCamera::Options options;
    options.fx = options.fy = 60;
    options.cx = 31.5;
    options.cy = 23.5;
    options.width = 64;
    options.height = 48;
    camera = *geometry::PinholeCamera::Create(options);
    for (int k = 0; k < count; ++k) {
      const Eigen::Vector3d eye(0.02 * k, 0.0, 0.5);
      ReferenceView view;
      view.camera = camera;
      view.X_WC = geometry::LookAt(eye, eye - Eigen::Vector3d(0, 0, 1), Eigen::Vector3d::UnitY());
      view.depth_mm = cv::Mat(48, 64, CV_16UC1);
      cv::Mat d(48, 64, CV_32FC2);
      for (int v = 0; v < 48; ++v) {
        for (int u = 0; u < 64; ++u) {
          const Eigen::Vector3d ray_W = view.X_WC.rotation() * camera.Ray(Eigen::Vector2d(u, v));
          const double s = -eye.z() / ray_W.z();  // the ray's C-depth to z = 0 (ray z_C = 1)
          const Eigen::Vector3d p_W = eye + s * ray_W;
          view.depth_mm.at<uint16_t>(v, u) = static_cast<uint16_t>(std::lround(s * 1000));
          d.at<cv::Vec2f>(v, u) = cv::Vec2f(static_cast<float>(p_W.x() + k), p_W.y());
        }
      }
      views.push_back(view);
      descriptors.push_back(d);
    }
  }
  ViewDescriptorsFunction Describe() const {
    return [this](int view) -> absl::StatusOr<ScaledDescriptors> {
      return ScaledDescriptors{descriptors.at(view), 1.0};
    };
  }
  // The world point view k sees at pixel (u, v).
  Eigen::Vector3d PointAt(int k, int u, int v) const {
    const double z = views[k].depth_mm.at<uint16_t>(v, u) * 1e-3;
    return views[k].X_WC * camera.BackProject(Eigen::Vector2d(u, v), z);
  }
};

TEST(ReferenceViewsTest, AveragesEveryViewThatSeesThePoint) {
  const PlaneViews plane(5);
  ReferenceViewsOptions options;
  options.border_px = 2;
  const auto reference =
      MultiViewReferenceDescriptor(plane.views, plane.Describe(), 0, {32, 24}, options);
  ASSERT_TRUE(reference.ok()) << reference.status();
  const Eigen::Vector3d p = plane.PointAt(0, 32, 24);
  EXPECT_NEAR(reference->p_W.z(), 0.0, 1e-3);
  ASSERT_EQ(reference->used.size(), 5u);
  EXPECT_EQ(reference->used.front().view, 0);
  EXPECT_EQ(reference->visible, 5);
  ASSERT_EQ(reference->descriptor.size(), 2u);
  EXPECT_NEAR(reference->descriptor[0], p.x() + 2.0, 1e-3);  // biases 0..4 average to 2
  EXPECT_NEAR(reference->descriptor[1], p.y(), 1e-3);
  // Each projection lands on the same world point.
  for (const ReferenceProjection& used : reference->used) {
    const Eigen::Vector3d seen_C = plane.views[used.view].X_WC.inverse() * reference->p_W;
    const Eigen::Vector2d uv = plane.camera.Project(seen_C);
    EXPECT_NEAR((uv - used.uv).norm(), 0.0, 1e-6);
  }
}

TEST(ReferenceViewsTest, SkipsOccludedAndOutsideViewsAndKeepsAtMostMaxViews) {
  PlaneViews plane(5);
  // Something 2 cm in front of the point in view 3.
  ReferenceViewsOptions options;
  options.border_px = 2;
  const Eigen::Vector3d p = plane.PointAt(0, 10, 24);
  const Eigen::Vector2d uv3 = plane.camera.Project(plane.views[3].X_WC.inverse() * p);
  cv::Mat& depth3 = plane.views[3].depth_mm;
  depth3.at<uint16_t>(static_cast<int>(std::lround(uv3.y())),
                      static_cast<int>(std::lround(uv3.x()))) -= 20;
  // u = 10 of view 0 is x = p.x; the views shifted by 4 cm (k = 2) see it at u ~ 5, k = 4 not
  // 2 px inside the image.
  const auto reference =
      MultiViewReferenceDescriptor(plane.views, plane.Describe(), 0, {10, 24}, options);
  ASSERT_TRUE(reference.ok()) << reference.status();
  std::vector<int> used;
  double bias = 0;
  for (const ReferenceProjection& projection : reference->used) {
    used.push_back(projection.view);
    bias += projection.view;
  }
  bias /= used.size();
  EXPECT_EQ(used, (std::vector<int>{0, 1, 2}));
  EXPECT_NEAR(reference->descriptor[0], p.x() + bias, 1e-3);

  options.max_views = 2;
  const auto two =
      MultiViewReferenceDescriptor(plane.views, plane.Describe(), 0, {10, 24}, options);
  ASSERT_TRUE(two.ok()) << two.status();
  EXPECT_EQ(two->used.size(), 2u);
  EXPECT_EQ(two->visible, 3);
  options.max_views = 1;
  const auto one =
      MultiViewReferenceDescriptor(plane.views, plane.Describe(), 0, {10, 24}, options);
  ASSERT_TRUE(one.ok()) << one.status();
  ASSERT_EQ(one->used.size(), 1u);
  EXPECT_NEAR(one->descriptor[0], p.x(), 1e-3);
}

TEST(ReferenceViewsTest, LeavesOutViewsThatDisagreeWithTheClickedOne) {
  const PlaneViews plane(5);
  ReferenceViewsOptions options;
  options.border_px = 2;
  // View k's descriptor is the clicked view's plus (k, 0): views 3 and 4 are farther than 2.5.
  options.max_distance_to_clicked = 2.5;
  const auto reference =
      MultiViewReferenceDescriptor(plane.views, plane.Describe(), 0, {32, 24}, options);
  ASSERT_TRUE(reference.ok()) << reference.status();
  const Eigen::Vector3d p = plane.PointAt(0, 32, 24);
  std::vector<int> used, disagreed;
  for (const ReferenceProjection& view : reference->used) {
    used.push_back(view.view);
    EXPECT_NEAR(view.distance_to_clicked, view.view, 1e-3);
  }
  for (const ReferenceProjection& view : reference->disagreed) {
    disagreed.push_back(view.view);
    EXPECT_NEAR(view.distance_to_clicked, view.view, 1e-3);
  }
  EXPECT_EQ(used, (std::vector<int>{0, 1, 2}));
  EXPECT_EQ(disagreed, (std::vector<int>{3, 4}));
  EXPECT_EQ(reference->visible, 5);
  EXPECT_NEAR(reference->descriptor[0], p.x() + 1.0, 1e-3);  // biases 0..2
  options.max_distance_to_clicked = -1;
  EXPECT_EQ(MultiViewReferenceDescriptor(plane.views, plane.Describe(), 0, {32, 24}, options)
                .status()
                .code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(ReferenceViewsTest, AClickBehindADepthEdgeIsNotLifted) {
  PlaneViews plane(3);
  ReferenceViewsOptions options;
  options.border_px = 2;
  // Something 10 cm nearer than the plane right of u = 33 in the clicked view: the click at
  // u = 32 is 1 px from its silhouette, where its depth may be the background's.
  cv::Mat& depth = plane.views[0].depth_mm;
  for (int v = 0; v < depth.rows; ++v) {
    for (int u = 33; u < depth.cols; ++u) depth.at<uint16_t>(v, u) -= 100;
  }
  const auto edge =
      MultiViewReferenceDescriptor(plane.views, plane.Describe(), 0, {32, 24}, options);
  EXPECT_EQ(edge.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_NE(edge.status().message().find("behind a depth edge"), std::string::npos)
      << edge.status();
  // Farther from it than edge_radius_px, or on its near side, the click is lifted.
  EXPECT_TRUE(
      MultiViewReferenceDescriptor(plane.views, plane.Describe(), 0, {29, 24}, options).ok());
  EXPECT_TRUE(
      MultiViewReferenceDescriptor(plane.views, plane.Describe(), 0, {33, 24}, options).ok());
  // A step of 2 cm (a part of the object) is within max_edge_jump_m.
  for (int v = 0; v < depth.rows; ++v) {
    for (int u = 33; u < depth.cols; ++u) depth.at<uint16_t>(v, u) += 80;
  }
  EXPECT_TRUE(
      MultiViewReferenceDescriptor(plane.views, plane.Describe(), 0, {32, 24}, options).ok());
}

TEST(ReferenceViewsTest, RejectsBadArgumentsAndMissingDepth) {
  PlaneViews plane(3);
  const ReferenceViewsOptions options;
  EXPECT_EQ(MultiViewReferenceDescriptor(plane.views, plane.Describe(), 3, {1, 1}, options)
                .status()
                .code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(MultiViewReferenceDescriptor(plane.views, plane.Describe(), 0, {64, 1}, options)
                .status()
                .code(),
            absl::StatusCode::kInvalidArgument);
  ReferenceViewsOptions none = options;
  none.max_views = 0;
  EXPECT_EQ(MultiViewReferenceDescriptor(plane.views, plane.Describe(), 0, {1, 1}, none)
                .status()
                .code(),
            absl::StatusCode::kInvalidArgument);
  plane.views[1].depth_mm = cv::Mat(10, 10, CV_16UC1, cv::Scalar(500));
  EXPECT_EQ(MultiViewReferenceDescriptor(plane.views, plane.Describe(), 0, {30, 20}, options)
                .status()
                .code(),
            absl::StatusCode::kInvalidArgument);
  plane.views[1].depth_mm = plane.views[2].depth_mm.clone();
  plane.views[0].depth_mm.at<uint16_t>(20, 30) = 0;
  const auto no_depth =
      MultiViewReferenceDescriptor(plane.views, plane.Describe(), 0, {30, 20}, options);
  EXPECT_EQ(no_depth.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_NE(no_depth.status().message().find("no depth"), std::string::npos);
}

}  // namespace
}  // namespace don::model
