#include "core/training/correspondence_finder.h"

#include <cmath>

#include "core/sim/world.h"
#include "gtest/gtest.h"

namespace don::training {
namespace {

// A textured box resting on the table, 10 x 8 x 6 cm, as a mesh of two triangles per face.
std::shared_ptr<sim::ObjectModel> MakeBox(float sx, float sy, float sz) {
  auto model = std::make_shared<sim::ObjectModel>();
  model->name = "box";
  sim::TriangleMesh& mesh = model->mesh;
  for (int i = 0; i < 8; ++i) {
    mesh.vertices.emplace_back((i & 1 ? 0.5f : -0.5f) * sx, (i & 2 ? 0.5f : -0.5f) * sy,
                               (i & 4 ? 1.f : 0.f) * sz);
  }
  const int faces[6][4] = {{0, 2, 3, 1}, {4, 5, 7, 6}, {0, 1, 5, 4},
                           {2, 6, 7, 3}, {0, 4, 6, 2}, {1, 3, 7, 5}};
  for (const auto& f : faces) {
    mesh.triangles.emplace_back(f[0], f[1], f[2]);
    mesh.triangles.emplace_back(f[0], f[2], f[3]);
  }
  mesh.triangle_materials.assign(mesh.triangles.size(), 0);
  mesh.materials.push_back(sim::Material{});
  return model;
}

struct View {
  FrameGeometry geometry;
  sim::RenderOutput render;
};

View RenderView(const sim::SimWorld& world, const geometry::PinholeCamera& camera,
                const Eigen::Vector3d& eye_W, const Eigen::Vector3d& target_W) {
  View view;
  view.geometry.camera = camera;
  view.geometry.X_WC = geometry::LookAt(eye_W, target_W);
  view.render = world.Render(camera, view.geometry.X_WC).value();
  view.render.depth_m.convertTo(view.geometry.depth_mm, CV_16UC1, 1000.0);
  view.geometry.mask = view.render.instance == 1;
  view.geometry.mask /= 255;
  return view;
}

class CorrespondenceFinderTest : public ::testing::Test {
 protected:
  void SetUp() override {
    world_ = sim::SimWorld::Create().value();
    X_WO_ = geometry::RigidTransform::Identity();
    X_WO_.translation() = world_->workspace_centre_W();
    ASSERT_TRUE(world_->AddObject(MakeBox(0.10f, 0.08f, 0.06f), X_WO_).ok());
  }
  std::unique_ptr<sim::SimWorld> world_;
  geometry::RigidTransform X_WO_;
  const geometry::PinholeCamera camera_ = geometry::PinholeCamera::Carmine().Scaled(0.5);
};

TEST_F(CorrespondenceFinderTest, MatchesSeeTheSamePhysicalPoint) {
  ASSERT_TRUE(world_->Commit().ok());
  const Eigen::Vector3d target = X_WO_.translation() + Eigen::Vector3d(0, 0, 0.03);
  const View a = RenderView(*world_, camera_, target + Eigen::Vector3d(-0.35, 0.1, 0.35), target);
  const View b = RenderView(*world_, camera_, target + Eigen::Vector3d(-0.1, -0.4, 0.3), target);
  std::mt19937 rng(1);
  auto matches = FindCorrespondences(a.geometry, b.geometry, {}, &rng);
  ASSERT_TRUE(matches.ok()) << matches.status();
  ASSERT_GT(matches->size(), 500u);
  // Ground truth (evaluation only): both pixels see the same point of the object's surface,
  // up to the pixel footprint (~2 mm at 0.5 m for 320x240) and depth quantisation.
  std::vector<double> errors;
  const int w = camera_.width();
  for (size_t i = 0; i < matches->size(); ++i) {
    const int fa = matches->flat_a[i], fb = matches->flat_b[i];
    ASSERT_EQ(a.render.instance.at<uint16_t>(fa / w, fa % w), 1);
    const cv::Vec3f pa = a.render.surface_O.at<cv::Vec3f>(fa / w, fa % w);
    const cv::Vec3f pb = b.render.surface_O.at<cv::Vec3f>(fb / w, fb % w);
    errors.push_back(cv::norm(pa - pb));
  }
  std::sort(errors.begin(), errors.end());
  EXPECT_LT(errors[errors.size() / 2], 0.002);
  EXPECT_LT(errors[errors.size() * 95 / 100], 0.01);  // oblique faces stretch a pixel
}

TEST_F(CorrespondenceFinderTest, OccludedPointsAreRejected) {
  // A tall box between camera B and the object hides part of it.
  geometry::RigidTransform X_WBlocker = X_WO_;
  X_WBlocker.translation() += Eigen::Vector3d(-0.12, 0.0, 0.0);
  ASSERT_TRUE(world_->AddObject(MakeBox(0.03f, 0.2f, 0.2f), X_WBlocker).ok());
  ASSERT_TRUE(world_->Commit().ok());
  const Eigen::Vector3d target = X_WO_.translation() + Eigen::Vector3d(0, 0, 0.03);
  const View a = RenderView(*world_, camera_, target + Eigen::Vector3d(0.1, 0.35, 0.4), target);
  const View b = RenderView(*world_, camera_, target + Eigen::Vector3d(-0.45, 0.0, 0.12), target);
  std::mt19937 rng(2);
  auto matches = FindCorrespondences(a.geometry, b.geometry, {}, &rng);
  ASSERT_TRUE(matches.ok());
  const int w = camera_.width();
  int on_blocker = 0;
  for (size_t i = 0; i < matches->size(); ++i) {
    const int fb = matches->flat_b[i];
    // Every match lands on the object in B, never on the occluder in front of it.
    if (b.render.instance.at<uint16_t>(fb / w, fb % w) != 1) ++on_blocker;
  }
  EXPECT_EQ(on_blocker, 0);
  // Without the occlusion check many would land on the occluder.
  CorrespondenceOptions loose;
  loose.occlusion_tolerance_m = 10.0;
  loose.max_depth_gap_m = 10.0;
  auto unchecked = FindCorrespondences(a.geometry, b.geometry, loose, &rng);
  ASSERT_TRUE(unchecked.ok());
  int unchecked_on_blocker = 0;
  for (size_t i = 0; i < unchecked->size(); ++i) {
    const int fb = unchecked->flat_b[i];
    if (b.render.instance.at<uint16_t>(fb / w, fb % w) != 1) ++unchecked_on_blocker;
  }
  EXPECT_GT(unchecked_on_blocker, 50);
}

TEST_F(CorrespondenceFinderTest, RespectsSampleCountAndValidatesInput) {
  ASSERT_TRUE(world_->Commit().ok());
  const Eigen::Vector3d target = X_WO_.translation();
  const View a = RenderView(*world_, camera_, target + Eigen::Vector3d(-0.3, 0, 0.4), target);
  std::mt19937 rng(3);
  CorrespondenceOptions options;
  options.max_samples = 100;
  auto self = FindCorrespondences(a.geometry, a.geometry, options, &rng);
  ASSERT_TRUE(self.ok());
  EXPECT_LE(self->size(), 100u);
  EXPECT_GT(self->size(), 90u);
  EXPECT_EQ(self->flat_a, self->flat_b);  // identity pose: each pixel matches itself
  FrameGeometry bad = a.geometry;
  bad.depth_mm = cv::Mat(10, 10, CV_16UC1, cv::Scalar(0));
  auto status = FindCorrespondences(bad, a.geometry, options, &rng).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(status.message().find("10x10"), std::string::npos);
}

}  // namespace
}  // namespace don::training
