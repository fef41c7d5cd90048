#include "core/sim/renderer.h"

#include <cmath>
#include <memory>
#include <thread>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace don::sim {
namespace {

using geometry::PinholeCamera;
using geometry::RigidTransform;

// A camera whose principal point sits on a pixel centre (320, 240), so that the optical axis
// passes exactly through pixel (320, 240).
PinholeCamera CentredCamera() {
  PinholeCamera::Options o;
  o.fx = o.fy = 533.0;
  o.cx = 320.0;
  o.cy = 240.0;
  o.width = 640;
  o.height = 480;
  return PinholeCamera::Create(o).value();
}

// An axis-aligned square in the z = 0 plane of its frame, counter-clockwise seen from +z.
std::shared_ptr<TriangleMesh> Square(double half_size_m, const Eigen::Vector3f& rgb) {
  auto mesh = std::make_shared<TriangleMesh>();
  const float h = static_cast<float>(half_size_m);
  mesh->vertices = {{-h, -h, 0}, {h, -h, 0}, {h, h, 0}, {-h, h, 0}};
  mesh->uvs = {{0, 0}, {1, 0}, {1, 1}, {0, 1}};
  mesh->triangles = {{0, 1, 2}, {0, 2, 3}};
  mesh->triangle_materials = {0, 0};
  Material material;
  material.diffuse_rgb = rgb;
  mesh->materials = {material};
  return mesh;
}

// A regular grid sheet in the z = 0 plane: (n + 1)^2 vertices over [-h, h]^2.
std::shared_ptr<TriangleMesh> Sheet(double half_size_m, int n) {
  auto mesh = std::make_shared<TriangleMesh>();
  for (int j = 0; j <= n; ++j) {
    for (int i = 0; i <= n; ++i) {
      mesh->vertices.emplace_back(static_cast<float>(-half_size_m + 2 * half_size_m * i / n),
                                  static_cast<float>(-half_size_m + 2 * half_size_m * j / n), 0.f);
      mesh->uvs.emplace_back(static_cast<float>(i) / n, static_cast<float>(j) / n);
    }
  }
  for (int j = 0; j < n; ++j) {
    for (int i = 0; i < n; ++i) {
      const int a = j * (n + 1) + i, b = a + 1, c = a + n + 2, d = a + n + 1;
      mesh->triangles.emplace_back(a, b, c);
      mesh->triangles.emplace_back(a, c, d);
    }
  }
  mesh->triangle_materials.assign(mesh->triangles.size(), 0);
  mesh->materials = {Material()};
  return mesh;
}

std::vector<Eigen::Vector3f> Transformed(const TriangleMesh& mesh, const RigidTransform& X_WO) {
  std::vector<Eigen::Vector3f> out;
  for (const auto& p : mesh.vertices) out.push_back((X_WO * p.cast<double>()).cast<float>());
  return out;
}

RenderInstance Instance(int id, std::shared_ptr<TriangleMesh> mesh, const RigidTransform& X_WO) {
  RenderInstance instance;
  instance.instance_id = id;
  instance.vertices_W = Transformed(*mesh, X_WO);
  instance.mesh = std::move(mesh);
  return instance;
}

RigidTransform Translation(double x, double y, double z) {
  RigidTransform X = RigidTransform::Identity();
  X.translation() = Eigen::Vector3d(x, y, z);
  return X;
}

// A camera at height `height_m` above the origin looking straight down (-z of W).
RigidTransform LookingDown(double height_m) {
  return geometry::LookAt({0, 0, height_m}, {0, 0, 0}, Eigen::Vector3d::UnitY());
}

TEST(RendererTest, SmallSquareRendersWhereTheCameraProjects) {
  const PinholeCamera camera = PinholeCamera::Carmine();
  const RigidTransform X_WC =
      geometry::LookAt({0.3, -0.5, 0.7}, {0.0, 0.0, 0.0}, Eigen::Vector3d::UnitZ());
  // A point off the optical axis; a 1 cm square centred on it, facing the camera.
  const Eigen::Vector3d p_WQ(0.071, 0.043, 0.02);
  RigidTransform X_WO = X_WC;
  X_WO.translation() = p_WQ;
  X_WO.linear() = X_WC.linear() * Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitX());  // face C
  auto renderer = Renderer::Create({Instance(3, Square(0.005, {1, 0, 0}), X_WO)}).value();
  const RenderOutput out = renderer->Render(camera, X_WC, Lighting()).value();

  const Eigen::Vector2d uv_expected = camera.Project(X_WC.inverse() * p_WQ);
  double sum_u = 0, sum_v = 0;
  int count = 0;
  for (int v = 0; v < camera.height(); ++v) {
    for (int u = 0; u < camera.width(); ++u) {
      if (out.instance.at<uint16_t>(v, u) == 3) {
        sum_u += u;
        sum_v += v;
        ++count;
      }
    }
  }
  ASSERT_GT(count, 20);
  EXPECT_NEAR(sum_u / count, uv_expected.x(), 0.5);
  EXPECT_NEAR(sum_v / count, uv_expected.y(), 0.5);
  // The pixel nearest the projection shows the point, at its depth.
  const int u0 = static_cast<int>(std::lround(uv_expected.x()));
  const int v0 = static_cast<int>(std::lround(uv_expected.y()));
  EXPECT_EQ(out.instance.at<uint16_t>(v0, u0), 3);
  EXPECT_NEAR(out.depth_m.at<float>(v0, u0), (X_WC.inverse() * p_WQ).z(), 1e-3);
  const cv::Vec3f n = out.normal_C.at<cv::Vec3f>(v0, u0);
  EXPECT_NEAR(n[2], -1.0, 1e-4);  // facing the camera, along -z of C
}

TEST(RendererTest, RayThroughPrincipalPointHitsTheTargetExactly) {
  const PinholeCamera camera = CentredCamera();
  const Eigen::Vector3d p_WQ(0.0123, -0.0456, 0.0);
  const RigidTransform X_WC = geometry::LookAt({0.2, 0.1, 0.8}, p_WQ, Eigen::Vector3d::UnitZ());
  auto renderer =
      Renderer::Create({Instance(0, Square(0.5, {1, 1, 1}), Translation(0, 0, 0))}).value();
  const RenderOutput out = renderer->Render(camera, X_WC, Lighting()).value();
  const double z_expected = (X_WC.inverse() * p_WQ).z();
  EXPECT_NEAR(out.depth_m.at<float>(240, 320), z_expected, 1e-5);
  const Eigen::Vector3d p_CQ = camera.BackProject({320, 240}, out.depth_m.at<float>(240, 320));
  EXPECT_LT((X_WC * p_CQ - p_WQ).norm(), 1e-5);
}

TEST(RendererTest, DepthOfPlanesIsExact) {
  const PinholeCamera camera = PinholeCamera::Carmine();
  auto renderer =
      Renderer::Create({Instance(0, Square(2.0, {1, 1, 1}), Translation(0, 0, 0))}).value();
  // Fronto-parallel at 0.9 m: every pixel has depth 0.9.
  {
    const RenderOutput out = renderer->Render(camera, LookingDown(0.9), Lighting()).value();
    double max_error = 0;
    for (int v = 0; v < camera.height(); ++v)
      for (int u = 0; u < camera.width(); ++u)
        max_error = std::max(max_error, std::abs(out.depth_m.at<float>(v, u) - 0.9));
    EXPECT_LT(max_error, 1e-5);
  }
  // Tilted view: the plane n_C . p_C = d_C gives depth d_C / (n_C . ray(u, v)).
  {
    const RigidTransform X_WC =
        geometry::LookAt({0.1, -0.6, 0.8}, {0.05, 0.1, 0.0}, Eigen::Vector3d::UnitZ());
    const RenderOutput out = renderer->Render(camera, X_WC, Lighting()).value();
    const RigidTransform X_CW = X_WC.inverse();
    const Eigen::Vector3d n_C = X_CW.linear() * Eigen::Vector3d::UnitZ();
    const double d_C = n_C.dot(X_CW.translation());  // plane through the W origin
    double max_error = 0;
    int hits = 0;
    for (int v = 0; v < camera.height(); v += 7) {
      for (int u = 0; u < camera.width(); u += 7) {
        const double z = d_C / n_C.dot(camera.Ray({double(u), double(v)}));
        const float rendered = out.depth_m.at<float>(v, u);
        if (rendered == 0.f) continue;
        ++hits;
        max_error = std::max(max_error, std::abs(rendered - z));
      }
    }
    EXPECT_GT(hits, 5000);
    EXPECT_LT(max_error, 1e-5);
  }
}

TEST(RendererTest, MissesAreEmpty) {
  const PinholeCamera camera = PinholeCamera::Carmine();
  auto renderer =
      Renderer::Create({Instance(5, Square(0.01, {1, 1, 1}), Translation(0, 0, 0))}).value();
  Lighting lighting;
  lighting.background_rgb = {0, 0, 0};
  const RenderOutput out = renderer->Render(camera, LookingDown(1.0), lighting).value();
  EXPECT_EQ(out.rgb.type(), CV_8UC3);
  EXPECT_EQ(out.depth_m.type(), CV_32FC1);
  EXPECT_EQ(out.instance.type(), CV_16UC1);
  EXPECT_EQ(out.surface_O.type(), CV_32FC3);
  EXPECT_EQ(out.normal_C.type(), CV_32FC3);
  EXPECT_EQ(out.depth_m.at<float>(0, 0), 0.f);
  EXPECT_EQ(out.instance.at<uint16_t>(0, 0), 0);
  EXPECT_TRUE(std::isnan(out.surface_O.at<cv::Vec3f>(0, 0)[0]));
  EXPECT_EQ(out.normal_C.at<cv::Vec3f>(0, 0), cv::Vec3f(0, 0, 0));
  EXPECT_EQ(out.rgb.at<cv::Vec3b>(0, 0), cv::Vec3b(0, 0, 0));
}

TEST(RendererTest, InstanceIdsAndTableGroundTruth) {
  const PinholeCamera camera = PinholeCamera::Carmine();
  const RigidTransform X_WC = LookingDown(1.0);
  auto renderer =
      Renderer::Create({Instance(0, Square(1.0, {0.5, 0.5, 0.5}), Translation(0, 0, 0)),
                        Instance(1, Square(0.05, {1, 0, 0}), Translation(-0.2, 0, 0.05)),
                        Instance(7, Square(0.05, {0, 1, 0}), Translation(0.2, 0, 0.1))})
          .value();
  EXPECT_EQ(renderer->num_instances(), 3);
  EXPECT_EQ(renderer->num_triangles(), 6);
  const RenderOutput out = renderer->Render(camera, X_WC, Lighting()).value();
  auto pixel_of = [&](const Eigen::Vector3d& p_W) {
    const Eigen::Vector2d uv = camera.Project(X_WC.inverse() * p_W);
    return cv::Point(static_cast<int>(std::lround(uv.x())), static_cast<int>(std::lround(uv.y())));
  };
  const cv::Point table = pixel_of({0, 0.3, 0});
  const cv::Point first = pixel_of({-0.2, 0, 0.05});
  const cv::Point second = pixel_of({0.2, 0, 0.1});
  EXPECT_EQ(out.instance.at<uint16_t>(table), 0);
  EXPECT_EQ(out.instance.at<uint16_t>(first), 1);
  EXPECT_EQ(out.instance.at<uint16_t>(second), 7);
  EXPECT_NEAR(out.depth_m.at<float>(table), 1.0, 1e-5);
  EXPECT_NEAR(out.depth_m.at<float>(first), 0.95, 1e-5);
  EXPECT_NEAR(out.depth_m.at<float>(second), 0.9, 1e-5);
  // The table has no ground truth; objects report their rest surface in O (z = 0 plane).
  EXPECT_TRUE(std::isnan(out.surface_O.at<cv::Vec3f>(table)[0]));
  const cv::Vec3f s = out.surface_O.at<cv::Vec3f>(second);
  EXPECT_NEAR(s[0], 0.0, 2e-3);
  EXPECT_NEAR(s[1], 0.0, 2e-3);
  EXPECT_NEAR(s[2], 0.0, 1e-6);
  // Colour: the red square is red, the green one green (RGB order).
  const cv::Vec3b red = out.rgb.at<cv::Vec3b>(first), green = out.rgb.at<cv::Vec3b>(second);
  EXPECT_GT(red[0], 100);
  EXPECT_EQ(red[1], 0);
  EXPECT_EQ(red[2], 0);
  EXPECT_EQ(green[0], 0);
  EXPECT_GT(green[1], 100);
}

TEST(RendererTest, SurfaceCoordinatesFollowTheDeformation) {
  auto sheet = Sheet(0.1, 20);
  const int vertex = 7 * 21 + 12;  // an interior vertex
  const Eigen::Vector3f p_O_vertex = sheet->vertices[vertex];

  // Render A: the flat sheet on the table.
  RenderInstance a = Instance(2, sheet, Translation(0, 0, 0.01));
  // Render B: bent about the y axis into an arc of radius 0.15 m, then moved and rotated.
  RenderInstance b;
  b.instance_id = 2;
  b.mesh = sheet;
  RigidTransform X_WO = Translation(0.05, -0.03, 0.02);
  X_WO.linear() = Eigen::AngleAxisd(0.4, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  const double radius = 0.15;
  for (const auto& p : sheet->vertices) {
    const double angle = p.x() / radius;
    const Eigen::Vector3d bent(radius * std::sin(angle), p.y(), radius * (1 - std::cos(angle)));
    b.vertices_W.push_back((X_WO * bent).cast<float>());
  }
  const Eigen::Vector3d p_W_vertex_a = a.vertices_W[vertex].cast<double>();
  const Eigen::Vector3d p_W_vertex_b = b.vertices_W[vertex].cast<double>();

  const PinholeCamera camera = CentredCamera();
  for (int render = 0; render < 2; ++render) {
    const Eigen::Vector3d target = render == 0 ? p_W_vertex_a : p_W_vertex_b;
    auto renderer = Renderer::Create({render == 0 ? a : b}).value();
    // Look at the vertex so that it is seen exactly at pixel (320, 240).
    const RigidTransform X_WC = geometry::LookAt(target + Eigen::Vector3d(0.1, -0.2, 0.5), target);
    const RenderOutput out = renderer->Render(camera, X_WC, Lighting()).value();
    ASSERT_EQ(out.instance.at<uint16_t>(240, 320), 2) << "render " << render;
    const cv::Vec3f s = out.surface_O.at<cv::Vec3f>(240, 320);
    EXPECT_LT((Eigen::Vector3f(s[0], s[1], s[2]) - p_O_vertex).norm(), 1e-3) << "render " << render;
    // CastRay agrees.
    const Renderer::Hit hit = renderer->CastRay(X_WC.translation(), target - X_WC.translation());
    ASSERT_TRUE(hit.hit);
    EXPECT_EQ(hit.instance_id, 2);
    EXPECT_LT((hit.p_W - target).norm(), 1e-5);
    EXPECT_LT((hit.p_O_rest - p_O_vertex.cast<double>()).norm(), 1e-4);
    EXPECT_NEAR(hit.distance_m, (target - X_WC.translation()).norm(), 1e-5);
    EXPECT_NEAR(hit.normal_W.norm(), 1.0, 1e-5);
    EXPECT_LT(hit.normal_W.dot(target - X_WC.translation()), 0.0);
  }
}

TEST(RendererTest, NeighbouringPixelsSurfaceCoordinatesAgreeAcrossRigidMotion) {
  // Every pixel's surface_O maps through X_WO to the hit point: p_W = X_WO * surface_O.
  auto sheet = Sheet(0.1, 10);
  RigidTransform X_WO = Translation(0.02, 0.01, 0.05);
  X_WO.linear() = Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  auto renderer = Renderer::Create({Instance(1, sheet, X_WO)}).value();
  const PinholeCamera camera = PinholeCamera::Carmine();
  const RigidTransform X_WC = geometry::LookAt({0.3, 0.3, 0.6}, {0.02, 0.01, 0.05});
  const RenderOutput out = renderer->Render(camera, X_WC, Lighting()).value();
  int checked = 0;
  for (int v = 0; v < camera.height(); v += 5) {
    for (int u = 0; u < camera.width(); u += 5) {
      if (out.instance.at<uint16_t>(v, u) != 1) continue;
      const cv::Vec3f s = out.surface_O.at<cv::Vec3f>(v, u);
      const Eigen::Vector3d p_W = X_WO * Eigen::Vector3d(s[0], s[1], s[2]);
      const Eigen::Vector3d p_W_depth =
          X_WC * camera.BackProject({double(u), double(v)}, out.depth_m.at<float>(v, u));
      EXPECT_LT((p_W - p_W_depth).norm(), 1e-5);
      ++checked;
    }
  }
  EXPECT_GT(checked, 100);
}

TEST(RendererTest, ShadingFollowsLightAndShadows) {
  const PinholeCamera camera = PinholeCamera::Carmine();
  // A table and a floating occluder above its left part; light straight from above.
  auto renderer =
      Renderer::Create({Instance(0, Square(1.0, {0.5, 0.5, 0.5}), Translation(0, 0, 0)),
                        Instance(1, Square(0.05, {0.5, 0.5, 0.5}), Translation(-0.2, 0, 0.3))})
          .value();
  Lighting lighting;
  lighting.direction_to_light_W = {0, 0, 1};
  lighting.ambient = 0.2;
  lighting.intensity = 0.8;
  // From above the occluder would hide its own shadow: look from the side.
  const RigidTransform X_WC_side = geometry::LookAt({0.6, 0.0, 0.8}, {-0.2, 0.0, 0.0});
  const RenderOutput lit = renderer->Render(camera, X_WC_side, lighting).value();
  lighting.shadows = false;
  const RenderOutput unshadowed = renderer->Render(camera, X_WC_side, lighting).value();
  auto side_pixel = [&](const Eigen::Vector3d& p_W) {
    const Eigen::Vector2d uv = camera.Project(X_WC_side.inverse() * p_W);
    return cv::Point(static_cast<int>(std::lround(uv.x())), static_cast<int>(std::lround(uv.y())));
  };
  const cv::Point in_shadow = side_pixel({-0.2, 0.0, 0.0});
  const cv::Point in_light = side_pixel({0.2, 0.0, 0.0});
  ASSERT_EQ(lit.instance.at<uint16_t>(in_shadow), 0);  // the table, seen beside the occluder
  // Linear 0.5 * (0.2 + 0.8) = 0.5 -> sRGB 188; in shadow 0.5 * 0.2 = 0.1 -> sRGB 89.
  EXPECT_NEAR(lit.rgb.at<cv::Vec3b>(in_light)[0], 188, 1);
  EXPECT_NEAR(lit.rgb.at<cv::Vec3b>(in_shadow)[0], 89, 1);
  EXPECT_NEAR(unshadowed.rgb.at<cv::Vec3b>(in_shadow)[0], 188, 1);
}

TEST(RendererTest, TextureIsSampledWithObjConvention) {
  // A 2x2 texture: top row red, green; bottom row blue, white. t = 0 is the bottom row.
  auto texture = std::make_shared<cv::Mat>(2, 2, CV_8UC3);
  texture->at<cv::Vec3b>(0, 0) = {255, 0, 0};
  texture->at<cv::Vec3b>(0, 1) = {0, 255, 0};
  texture->at<cv::Vec3b>(1, 0) = {0, 0, 255};
  texture->at<cv::Vec3b>(1, 1) = {255, 255, 255};
  auto square = Square(0.2, {1, 1, 1});
  square->materials[0].texture = texture;
  // f = 500 px at 1 m: the texel centres below project exactly onto pixel centres.
  PinholeCamera::Options options;
  options.fx = options.fy = 500;
  options.cx = 320;
  options.cy = 240;
  options.width = 640;
  options.height = 480;
  const PinholeCamera camera = PinholeCamera::Create(options).value();
  // Camera above, image up = +y of W, so image right = +x of W.
  const RigidTransform X_WC = LookingDown(1.0);
  auto renderer = Renderer::Create({Instance(1, square, Translation(0, 0, 0))}).value();
  Lighting lighting;
  lighting.ambient = 1.0;
  lighting.intensity = 0.0;
  const RenderOutput out = renderer->Render(camera, X_WC, lighting).value();
  auto colour_at = [&](double x, double y) {
    const Eigen::Vector2d uv = camera.Project(X_WC.inverse() * Eigen::Vector3d(x, y, 0));
    return out.rgb.at<cv::Vec3b>(static_cast<int>(std::lround(uv.y())),
                                 static_cast<int>(std::lround(uv.x())));
  };
  // (s, t) = (0.25, 0.75) is texel (row 0, column 0): red. Bilinear blending at texel centres
  // is exact, so sample at the texel centres.
  EXPECT_EQ(colour_at(-0.1, 0.1), cv::Vec3b(255, 0, 0));
  EXPECT_EQ(colour_at(0.1, 0.1), cv::Vec3b(0, 255, 0));
  EXPECT_EQ(colour_at(-0.1, -0.1), cv::Vec3b(0, 0, 255));
  EXPECT_EQ(colour_at(0.1, -0.1), cv::Vec3b(255, 255, 255));
}

TEST(RendererTest, MipmapsAverageMinifiedTexturesInLinearLight) {
  // A one-texel black / white checker, 256 x 256 texels on 0.2 m, seen from 1.5 m: one pixel
  // covers about 7 texels across, so the texture should average to linear 0.5 (sRGB 188).
  auto texture = std::make_shared<cv::Mat>(256, 256, CV_8UC3);
  for (int y = 0; y < 256; ++y)
    for (int x = 0; x < 256; ++x)
      texture->at<cv::Vec3b>(y, x) = (x + y) % 2 ? cv::Vec3b(255, 255, 255) : cv::Vec3b(0, 0, 0);
  auto square = Square(0.1, {1, 1, 1});
  square->materials[0].texture = texture;
  const PinholeCamera camera = PinholeCamera::Carmine();
  Lighting lighting;
  lighting.ambient = 1.0;
  lighting.intensity = 0.0;
  const RigidTransform X_WC = LookingDown(1.5);
  const cv::Rect centre(300, 220, 40, 40);  // well inside the square (~71 px across)
  for (const auto filter :
       {Renderer::TextureFilter::kTrilinear, Renderer::TextureFilter::kNearestMipmap,
        Renderer::TextureFilter::kBilinear}) {
    const bool mipmaps = filter != Renderer::TextureFilter::kBilinear;
    Renderer::Options options;
    options.texture_filter = filter;
    auto renderer = Renderer::Create({Instance(1, square, Translation(0, 0, 0))}, options).value();
    const RenderOutput out = renderer->Render(camera, X_WC, lighting).value();
    cv::Mat channel;
    cv::extractChannel(out.rgb(centre), channel, 0);
    double lo, hi;
    cv::minMaxLoc(channel, &lo, &hi);
    if (mipmaps) {
      EXPECT_NEAR(cv::mean(channel)[0], 188, 4);
      EXPECT_GT(lo, 170);
      EXPECT_LT(hi, 205);
    } else {
      EXPECT_GT(hi - lo, 80);  // aliased: bilinear point samples of the checker
    }
  }
}

TEST(RendererTest, ConcurrentRendersAgree) {
  auto renderer = Renderer::Create({Instance(1, Sheet(0.1, 30), Translation(0, 0, 0))}).value();
  const PinholeCamera camera = PinholeCamera::Carmine();
  const RigidTransform X_WC = geometry::LookAt({0.2, 0.1, 0.5}, {0, 0, 0});
  const RenderOutput reference = renderer->Render(camera, X_WC, Lighting()).value();
  std::vector<RenderOutput> outputs(3);
  std::vector<std::thread> threads;
  for (auto& output : outputs) {
    threads.emplace_back([&] { output = renderer->Render(camera, X_WC, Lighting()).value(); });
  }
  for (auto& t : threads) t.join();
  for (const auto& output : outputs) {
    EXPECT_EQ(cv::norm(output.rgb, reference.rgb, cv::NORM_INF), 0);
    EXPECT_EQ(cv::norm(output.depth_m, reference.depth_m, cv::NORM_INF), 0);
  }
  // RenderInto reuses the buffers.
  RenderOutput reused = reference;
  reused.rgb = reference.rgb.clone();
  const uchar* data = reused.rgb.data;
  ASSERT_TRUE(renderer->RenderInto(camera, X_WC, Lighting(), &reused).ok());
  EXPECT_EQ(reused.rgb.data, data);
}

TEST(RendererTest, RejectsBadInput) {
  using ::testing::HasSubstr;
  EXPECT_EQ(Renderer::Create({}).status().code(), absl::StatusCode::kInvalidArgument);

  RenderInstance no_mesh;
  EXPECT_EQ(Renderer::Create({no_mesh}).status().code(), absl::StatusCode::kInvalidArgument);

  RenderInstance mismatched = Instance(1, Square(0.1, {1, 1, 1}), Translation(0, 0, 0));
  mismatched.vertices_W.pop_back();
  auto status = Renderer::Create({mismatched}).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(status.message()), HasSubstr("3 vertices_W for a mesh of 4"));

  auto bad_index_mesh = Square(0.1, {1, 1, 1});
  bad_index_mesh->triangles[1] = {0, 2, 4};
  status = Renderer::Create({Instance(1, bad_index_mesh, Translation(0, 0, 0))}).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(status.message()), HasSubstr("vertex index 4"));

  auto bad_material = Square(0.1, {1, 1, 1});
  bad_material->triangle_materials[0] = 3;
  EXPECT_EQ(Renderer::Create({Instance(1, bad_material, Translation(0, 0, 0))}).status().code(),
            absl::StatusCode::kInvalidArgument);

  auto bad_texture = Square(0.1, {1, 1, 1});
  bad_texture->materials[0].texture = std::make_shared<cv::Mat>(4, 4, CV_8UC1);
  EXPECT_EQ(Renderer::Create({Instance(1, bad_texture, Translation(0, 0, 0))}).status().code(),
            absl::StatusCode::kInvalidArgument);

  RenderInstance nan_vertex = Instance(1, Square(0.1, {1, 1, 1}), Translation(0, 0, 0));
  nan_vertex.vertices_W[2].x() = std::nanf("");
  EXPECT_EQ(Renderer::Create({nan_vertex}).status().code(), absl::StatusCode::kInvalidArgument);

  EXPECT_EQ(Renderer::Create({Instance(4, Square(0.1, {1, 1, 1}), Translation(0, 0, 0)),
                              Instance(4, Square(0.1, {1, 1, 1}), Translation(1, 0, 0))})
                .status()
                .code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(Renderer::Create({Instance(70000, Square(0.1, {1, 1, 1}), Translation(0, 0, 0))})
                .status()
                .code(),
            absl::StatusCode::kInvalidArgument);

  auto renderer =
      Renderer::Create({Instance(1, Square(0.1, {1, 1, 1}), Translation(0, 0, 0))}).value();
  Lighting zero_light;
  zero_light.direction_to_light_W = Eigen::Vector3d::Zero();
  EXPECT_EQ(renderer->Render(PinholeCamera::Carmine(), LookingDown(1), zero_light).status().code(),
            absl::StatusCode::kInvalidArgument);
  RigidTransform nan_pose = LookingDown(1);
  nan_pose.translation().x() = NAN;
  EXPECT_EQ(renderer->Render(PinholeCamera::Carmine(), nan_pose, Lighting()).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_FALSE(renderer->CastRay({0, 0, 1}, {0, 0, 0}).hit);
  EXPECT_FALSE(renderer->CastRay({0, 0, 1}, {0, 0, 1}).hit);  // pointing away
}

}  // namespace
}  // namespace don::sim
