#include "core/fusion/mesh_depth_renderer.h"

#include <gtest/gtest.h>

namespace don::fusion {
namespace {

// A 2 m x 2 m square at z = 0 in W seen from straight above.
TEST(MeshDepthRendererTest, RendersZDepthOfAPlane) {
  const std::vector<Eigen::Vector3f> vertices = {
      {-1, -1, 0}, {1, -1, 0}, {1, 1, 0}, {-1, 1, 0}};
  const std::vector<Eigen::Vector3i> triangles = {{0, 1, 2}, {0, 2, 3}};
  auto renderer = MeshDepthRenderer::Create(vertices, triangles, {});
  ASSERT_TRUE(renderer.ok()) << renderer.status();
  const auto camera = geometry::PinholeCamera::Carmine().Scaled(0.25);
  // Camera 0.5 m above, tilted 20 degrees about its x axis: z-depth varies across rows.
  const geometry::RigidTransform X_WC =
      geometry::LookAt({0, -0.5 * std::tan(0.35), 0.5}, {0, 0, 0}, Eigen::Vector3d::UnitY());
  cv::Mat depth, ids;
  ASSERT_TRUE((*renderer)->Render(camera, X_WC, &depth, &ids).ok());
  const geometry::RigidTransform X_CW = X_WC.inverse();
  for (int v = 0; v < camera.height(); v += 7) {
    for (int u = 0; u < camera.width(); u += 7) {
      ASSERT_GE(ids.at<int>(v, u), 0);
      // Expected: intersect the pixel's ray with z_W = 0.
      const Eigen::Vector3d ray_W = X_WC.linear() * camera.Ray(Eigen::Vector2d(u, v));
      const double t = -X_WC.translation().z() / ray_W.z();
      const Eigen::Vector3d p_C = X_CW * (X_WC.translation() + t * ray_W);
      EXPECT_NEAR(depth.at<float>(v, u), p_C.z(), 1e-5) << u << "," << v;
    }
  }
}

TEST(MeshDepthRendererTest, RejectsBadMeshes) {
  EXPECT_EQ(MeshDepthRenderer::Create({}, {}, {}).status().code(),
            absl::StatusCode::kInvalidArgument);
  const auto status = MeshDepthRenderer::Create({{0, 0, 0}}, {{0, 1, 2}}, {}).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(status.message().find("outside [0, 1)"), std::string::npos) << status;
}

}  // namespace
}  // namespace don::fusion
