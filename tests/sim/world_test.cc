#include "core/sim/world.h"

#include <cmath>

#include "core/sim/deformation.h"
#include "core/sim/ground_truth.h"
#include "gtest/gtest.h"

namespace don::sim {
namespace {

// A procedurally made box-like object (a subdivided cube), 0.12 x 0.06 x 0.05 m, textured.
std::shared_ptr<ObjectModel> MakeBoxModel() {
  auto model = std::make_shared<ObjectModel>();
  model->name = "test_box";
  model->category = "other";
  TriangleMesh& mesh = model->mesh;
  const int n = 12;
  const Eigen::Vector3f half(0.06f, 0.03f, 0.025f);
  // Six faces, each an n x n grid.
  for (int axis = 0; axis < 3; ++axis) {
    for (int sign : {-1, 1}) {
      const int base = static_cast<int>(mesh.vertices.size());
      const int a = (axis + 1) % 3, b = (axis + 2) % 3;
      for (int i = 0; i <= n; ++i) {
        for (int j = 0; j <= n; ++j) {
          Eigen::Vector3f p;
          p[axis] = sign * half[axis];
          p[a] = (2.f * i / n - 1.f) * half[a];
          p[b] = (2.f * j / n - 1.f) * half[b];
          p.z() += half.z();  // bottom at z = 0
          mesh.vertices.push_back(p);
          mesh.uvs.emplace_back(static_cast<float>(i) / n, static_cast<float>(j) / n);
        }
      }
      for (int i = 0; i < n; ++i) {
        for (int j = 0; j < n; ++j) {
          const int v00 = base + i * (n + 1) + j, v10 = v00 + n + 1, v01 = v00 + 1,
                    v11 = v10 + 1;
          if (sign > 0) {
            mesh.triangles.emplace_back(v00, v10, v11);
            mesh.triangles.emplace_back(v00, v11, v01);
          } else {
            mesh.triangles.emplace_back(v00, v11, v10);
            mesh.triangles.emplace_back(v00, v01, v11);
          }
        }
      }
    }
  }
  mesh.triangle_materials.assign(mesh.triangles.size(), 0);
  Material material;
  auto texture = std::make_shared<cv::Mat>(64, 64, CV_8UC3);
  cv::randu(*texture, 0, 255);
  material.texture = texture;
  mesh.materials.push_back(material);
  return model;
}

TEST(DeformationTest, KeepsBottomOnTableAndIsIdentityWhenZero) {
  auto model = MakeBoxModel();
  const auto bounds = model->mesh.Bounds();
  EXPECT_EQ(Deform(model->mesh.vertices, bounds, Deformation{}), model->mesh.vertices);
  Deformation d;
  d.squash = 0.8;
  d.twist_rad = 0.4;
  d.bend_curvature_per_m = 4.0;
  const auto deformed = Deform(model->mesh.vertices, bounds, d);
  float min_z = 1e9f, max_z = -1e9f;
  double max_move = 0;
  for (size_t i = 0; i < deformed.size(); ++i) {
    min_z = std::min(min_z, deformed[i].z());
    max_z = std::max(max_z, deformed[i].z());
    max_move = std::max<double>(max_move, (deformed[i] - model->mesh.vertices[i]).norm());
  }
  EXPECT_NEAR(min_z, 0.f, 1e-6);
  EXPECT_NEAR(max_z, 0.8f * 0.05f, 1e-6);
  EXPECT_GT(max_move, 0.005);  // it really deforms
  EXPECT_LT(max_move, 0.06);   // bounded
}

TEST(DeformationTest, RandomIsBounded) {
  std::mt19937 rng(3);
  for (int i = 0; i < 100; ++i) {
    const Deformation d = Deformation::Random(1.0, 0.2, &rng);
    EXPECT_GE(d.squash, 0.75 - 1e-12);
    EXPECT_LE(std::abs(d.twist_rad), 35.0 * M_PI / 180.0 + 1e-12);
    EXPECT_LE(std::abs(d.bend_curvature_per_m * 0.2), 50.0 * M_PI / 180.0 + 1e-12);
  }
}

TEST(SimWorldTest, GroundTruthSurfacePointOfOneVertexAgreesAcrossDeformedRenders) {
  auto model = MakeBoxModel();
  const geometry::PinholeCamera camera = geometry::PinholeCamera::Carmine();
  // One physical vertex on the top face, away from edges.
  int vertex = -1;
  for (size_t i = 0; i < model->mesh.vertices.size(); ++i) {
    const Eigen::Vector3f& v = model->mesh.vertices[i];
    if (std::abs(v.z() - 0.05f) < 1e-6 && std::abs(v.x() - 0.02f) < 1e-6 &&
        std::abs(v.y()) < 1e-6) {
      vertex = static_cast<int>(i);
    }
  }
  ASSERT_GE(vertex, 0);
  std::vector<Eigen::Vector3f> seen_O;
  int k = 0;
  for (const Deformation& d :
       {Deformation{}, Deformation{0.85, 0.3, 3.0}, Deformation{0.9, -0.4, -2.5}}) {
    auto world = SimWorld::Create().value();
    geometry::RigidTransform X_WO = geometry::RigidTransform::Identity();
    X_WO.rotate(Eigen::AngleAxisd(0.3 * k, Eigen::Vector3d::UnitZ()));
    X_WO.translation() = world->workspace_centre_W() + Eigen::Vector3d(0.01 * k, -0.02 * k, 0);
    ASSERT_TRUE(world->AddObject(model, X_WO, d).ok());
    ASSERT_TRUE(world->Commit().ok());
    const Eigen::Vector3d p_W = world->ObjectVertices_W(world->objects()[0])[vertex].cast<double>();
    const geometry::RigidTransform X_WC =
        geometry::LookAt(p_W + Eigen::Vector3d(-0.25, 0.1 * k, 0.45), p_W);
    auto render = world->Render(camera, X_WC);
    ASSERT_TRUE(render.ok()) << render.status();
    const Eigen::Vector2d uv = camera.Project(X_WC.inverse() * p_W);
    const int u = static_cast<int>(std::lround(uv.x())), v = static_cast<int>(std::lround(uv.y()));
    ASSERT_EQ(render->instance.at<uint16_t>(v, u), 1);
    const cv::Vec3f s = render->surface_O.at<cv::Vec3f>(v, u);
    seen_O.emplace_back(s[0], s[1], s[2]);
    ++k;
  }
  // The pixel nearest the vertex sees a surface point within ~1 pixel footprint (~1 mm at
  // 0.5 m) of the rest vertex, in every deformed configuration.
  for (const auto& p_O : seen_O) {
    EXPECT_LT((p_O - model->mesh.vertices[vertex]).norm(), 1.5e-3) << p_O.transpose();
  }
}

TEST(SimWorldTest, GroundTruthRoundTripsThroughDisk) {
  auto world = SimWorld::Create().value();
  geometry::RigidTransform X_WO = geometry::RigidTransform::Identity();
  X_WO.translation() = world->workspace_centre_W();
  ASSERT_TRUE(world->AddObject(MakeBoxModel(), X_WO, Deformation{0.9, 0.2, 2.0}).ok());
  ASSERT_TRUE(world->Commit().ok());
  const auto camera = geometry::PinholeCamera::Carmine().Scaled(0.25);
  const auto X_WC = geometry::LookAt(X_WO.translation() + Eigen::Vector3d(-0.3, 0, 0.4),
                                     X_WO.translation());
  auto render = world->Render(camera, X_WC);
  ASSERT_TRUE(render.ok());
  const auto dir = std::filesystem::temp_directory_path() / "don_gt_test";
  std::filesystem::remove_all(dir);
  ASSERT_TRUE(WriteGroundTruthFrame(dir, 7, *render).ok());
  auto truth = ReadGroundTruthFrame(dir, 7);
  ASSERT_TRUE(truth.ok()) << truth.status();
  EXPECT_EQ(cv::norm(truth->instance, render->instance, cv::NORM_INF), 0);
  int object_pixels = 0;
  for (int r = 0; r < camera.height(); ++r) {
    for (int c = 0; c < camera.width(); ++c) {
      EXPECT_NEAR(truth->depth_m.at<float>(r, c), render->depth_m.at<float>(r, c), 6e-5);
      if (render->instance.at<uint16_t>(r, c) == 0) continue;
      ++object_pixels;
      const cv::Vec3f a = truth->surface_O.at<cv::Vec3f>(r, c);
      const cv::Vec3f b = render->surface_O.at<cv::Vec3f>(r, c);
      EXPECT_LT(cv::norm(a - b), 1e-5);
    }
  }
  EXPECT_GT(object_pixels, 100);
  std::filesystem::remove_all(dir);
}

TEST(SimWorldTest, PlaceRandomlyRejectsTooManyObjectsAndNeedsCommit) {
  auto world = SimWorld::Create().value();
  std::mt19937 rng(1);
  std::vector<std::shared_ptr<const ObjectModel>> many(40, MakeBoxModel());
  const absl::Status status = world->PlaceRandomly(many, 0.0, &rng);
  EXPECT_EQ(status.code(), absl::StatusCode::kResourceExhausted);
  ASSERT_TRUE(world->PlaceRandomly({MakeBoxModel(), MakeBoxModel()}, 0.5, &rng).ok());
  EXPECT_EQ(world->objects().size(), 2u);
  EXPECT_EQ(world->Render(geometry::PinholeCamera::Carmine(), geometry::RigidTransform::Identity())
                .status()
                .code(),
            absl::StatusCode::kFailedPrecondition);
  geometry::RigidTransform floating = geometry::RigidTransform::Identity();
  floating.translation().z() = 0.1;
  EXPECT_EQ(world->AddObject(MakeBoxModel(), floating).status().code(),
            absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace don::sim
