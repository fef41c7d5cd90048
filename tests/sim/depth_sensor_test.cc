#include "core/sim/depth_sensor.h"

#include <cmath>
#include <memory>
#include <random>

#include "core/sim/renderer.h"
#include "gtest/gtest.h"

namespace don::sim {
namespace {

using geometry::PinholeCamera;
using geometry::RigidTransform;

// A large plane (the z = 0 plane of W) for the depth tests.
std::unique_ptr<Renderer> PlaneRenderer() {
  auto mesh = std::make_shared<TriangleMesh>();
  const float h = 10.f;
  mesh->vertices = {{-h, -h, 0}, {h, -h, 0}, {h, h, 0}, {-h, h, 0}};
  mesh->triangles = {{0, 1, 2}, {0, 2, 3}};
  mesh->materials = {Material()};
  RenderInstance instance;
  instance.mesh = mesh;
  instance.vertices_W = mesh->vertices;
  return Renderer::Create({instance}).value();
}

RenderOutput RenderPlane(const RigidTransform& X_WC) {
  return PlaneRenderer()->Render(PinholeCamera::Carmine(), X_WC, Lighting()).value();
}

RigidTransform LookingDown(double height_m) {
  return geometry::LookAt({0, 0, height_m}, {0, 0, 0}, Eigen::Vector3d::UnitY());
}

DepthSensor::Options NoDropouts() {
  DepthSensor::Options o;
  o.speckle_dropout_probability = 0;
  o.edge_dropout_probability = 0;
  return o;
}

TEST(DepthSensorTest, NoiselessQuantisesToMillimetres) {
  const PinholeCamera camera = PinholeCamera::Carmine();
  const RenderOutput render = RenderPlane(LookingDown(0.9004));
  DepthSensor::Options options;
  options.noiseless = true;
  const DepthSensor sensor = DepthSensor::Create(options).value();
  const cv::Mat depth_mm = sensor.Measure(render, camera, 1u).value();
  ASSERT_EQ(depth_mm.type(), CV_16UC1);
  ASSERT_EQ(depth_mm.size(), cv::Size(640, 480));
  double lo, hi;
  cv::minMaxLoc(depth_mm, &lo, &hi);
  EXPECT_EQ(lo, 900);
  EXPECT_EQ(hi, 900);
}

TEST(DepthSensorTest, AxialNoiseHasTheModelledSigma) {
  const PinholeCamera camera = PinholeCamera::Carmine();
  const double z = 1.2;
  const RenderOutput render = RenderPlane(LookingDown(z));
  const DepthSensor sensor = DepthSensor::Create(NoDropouts()).value();
  std::mt19937 rng(42);
  const cv::Mat depth_mm = sensor.Measure(render, camera, &rng).value();
  // sigma(1.2 m, ~0) = 0.0012 + 0.0019 * 0.8^2 = 2.416 mm (+ a negligible angle term, and
  // 1/12 mm^2 of quantisation variance); pixel rays are up to 31 degrees off the normal.
  double sum = 0, sum_sq = 0, expected_var = 0;
  int valid = 0;
  for (int v = 0; v < camera.height(); ++v) {
    for (int u = 0; u < camera.width(); ++u) {
      const uint16_t mm = depth_mm.at<uint16_t>(v, u);
      ASSERT_GT(mm, 0) << u << ", " << v;
      const double error_mm = mm - 1000.0 * z;
      sum += error_mm;
      sum_sq += error_mm * error_mm;
      const Eigen::Vector3d ray = camera.Ray({double(u), double(v)}).normalized();
      const double sigma_mm = 1000 * sensor.AxialSigma(z, std::acos(ray.z()));
      expected_var += sigma_mm * sigma_mm + 1.0 / 12;
      ++valid;
    }
  }
  const double mean = sum / valid, stddev = std::sqrt(sum_sq / valid - mean * mean);
  const double expected_stddev = std::sqrt(expected_var / valid);
  EXPECT_NEAR(expected_stddev, 2.43, 0.02);
  EXPECT_NEAR(mean, 0.0, 0.05);
  EXPECT_NEAR(stddev, expected_stddev, 0.03 * expected_stddev);
}

TEST(DepthSensorTest, SigmaFollowsNguyenModel) {
  const DepthSensor sensor = DepthSensor::Create(DepthSensor::Options()).value();
  EXPECT_NEAR(sensor.AxialSigma(0.4, 0.0), 0.0012, 1e-12);
  EXPECT_NEAR(sensor.AxialSigma(2.4, 0.0), 0.0012 + 0.0019 * 4, 1e-12);
  // theta = 60 deg at 1 m: theta / (pi/2 - theta) = 2, so the angle term is 0.0001 * 4.
  EXPECT_NEAR(sensor.AxialSigma(1.0, M_PI / 3), 0.0012 + 0.0019 * 0.36 + 0.0004, 1e-12);
}

TEST(DepthSensorTest, DeterministicForASeed) {
  const PinholeCamera camera = PinholeCamera::Carmine();
  const RenderOutput render = RenderPlane(geometry::LookAt({0, -1, 1}, {0, 0, 0}));
  const DepthSensor sensor = DepthSensor::Create(DepthSensor::Options()).value();
  const cv::Mat a = sensor.Measure(render, camera, 7u).value();
  const cv::Mat b = sensor.Measure(render, camera, 7u).value();
  const cv::Mat c = sensor.Measure(render, camera, 8u).value();
  EXPECT_EQ(cv::norm(a, b, cv::NORM_INF), 0);
  EXPECT_GT(cv::norm(a, c, cv::NORM_INF), 0);
}

TEST(DepthSensorTest, ThreadCountDoesNotChangeTheResult) {
  const PinholeCamera camera = PinholeCamera::Carmine();
  const RenderOutput render = RenderPlane(geometry::LookAt({0, -1, 1}, {0, 0, 0}));
  DepthSensor::Options options;
  options.lateral_sigma_px = 0.8;
  options.num_threads = 1;
  const cv::Mat one = DepthSensor::Create(options).value().Measure(render, camera, 9u).value();
  options.num_threads = 3;
  const cv::Mat three = DepthSensor::Create(options).value().Measure(render, camera, 9u).value();
  EXPECT_EQ(cv::norm(one, three, cv::NORM_INF), 0);
}

TEST(DepthSensorTest, RangeLimits) {
  const PinholeCamera camera = PinholeCamera::Carmine();
  const DepthSensor sensor = DepthSensor::Create(NoDropouts()).value();
  EXPECT_EQ(cv::countNonZero(sensor.Measure(RenderPlane(LookingDown(0.30)), camera, 1u).value()),
            0);
  EXPECT_EQ(cv::countNonZero(sensor.Measure(RenderPlane(LookingDown(3.8)), camera, 1u).value()), 0);
  EXPECT_EQ(cv::countNonZero(sensor.Measure(RenderPlane(LookingDown(1.0)), camera, 1u).value()),
            640 * 480);
  // Nothing hit (looking up) is invalid too.
  const RenderOutput sky =
      RenderPlane(geometry::LookAt({0, 0, 1}, {0, 0, 2}, Eigen::Vector3d::UnitY()));
  EXPECT_EQ(cv::countNonZero(sensor.Measure(sky, camera, 1u).value()), 0);
}

TEST(DepthSensorTest, GrazingAnglesDropOut) {
  const PinholeCamera camera = PinholeCamera::Carmine();
  const DepthSensor sensor = DepthSensor::Create(NoDropouts()).value();
  // The optical axis meets the plane at 87 degrees from its normal: the centre rows are gone.
  const double angle = 87.0 * M_PI / 180;
  const Eigen::Vector3d eye(0, -std::sin(angle), std::cos(angle));
  const RenderOutput render = RenderPlane(geometry::LookAt(eye, {0, 0, 0}));
  const cv::Mat depth_mm = sensor.Measure(render, camera, 3u).value();
  ASSERT_GT(render.depth_m.at<float>(240, 320), 0.9f);  // the plane is there
  const cv::Rect centre(300, 230, 40, 20);
  EXPECT_EQ(cv::countNonZero(depth_mm(centre)), 0);
  // Frontal view of the same plane keeps everything.
  const cv::Mat frontal = sensor.Measure(RenderPlane(LookingDown(1.0)), camera, 3u).value();
  EXPECT_EQ(cv::countNonZero(frontal), 640 * 480);
  // Between the ramp ends some survive: 77.5 deg, half-way up the 70-85 degree ramp.
  const double mid = 77.5 * M_PI / 180;
  const RenderOutput half =
      RenderPlane(geometry::LookAt(Eigen::Vector3d(0, -std::sin(mid), std::cos(mid)), {0, 0, 0}));
  const cv::Mat half_mm = sensor.Measure(half, camera, 3u).value();
  const int survivors = cv::countNonZero(half_mm(cv::Rect(310, 235, 20, 10)));
  EXPECT_GT(survivors, 40);
  EXPECT_LT(survivors, 160);
}

TEST(DepthSensorTest, DiscontinuitiesDropOut) {
  // A box top 10 cm above the plane: its outline has 3x3 depth jumps of 10 cm.
  auto mesh = std::make_shared<TriangleMesh>();
  mesh->vertices = {{-10, -10, 0},      {10, -10, 0},         {10, 10, 0},
                    {-10, 10, 0},       {-0.1f, -0.1f, 0.1f}, {0.1f, -0.1f, 0.1f},
                    {0.1f, 0.1f, 0.1f}, {-0.1f, 0.1f, 0.1f}};
  mesh->triangles = {{0, 1, 2}, {0, 2, 3}, {4, 5, 6}, {4, 6, 7}};
  mesh->materials = {Material()};
  RenderInstance instance;
  instance.mesh = mesh;
  instance.vertices_W = mesh->vertices;
  auto renderer = Renderer::Create({instance}).value();
  const PinholeCamera camera = PinholeCamera::Carmine();
  const RigidTransform X_WC = LookingDown(1.0);
  const RenderOutput render = renderer->Render(camera, X_WC, Lighting()).value();
  DepthSensor::Options options = NoDropouts();
  options.edge_dropout_probability = 1.0;
  const cv::Mat depth_mm = DepthSensor::Create(options).value().Measure(render, camera, 5u).value();
  // The box's edge at x = 0.1 m lies between columns; the columns on both sides are dropped.
  const double u_edge = camera.Project(X_WC.inverse() * Eigen::Vector3d(0.1, 0, 0.1)).x();
  const int v = 240;
  EXPECT_EQ(depth_mm.at<uint16_t>(v, static_cast<int>(std::floor(u_edge))), 0);
  EXPECT_EQ(depth_mm.at<uint16_t>(v, static_cast<int>(std::ceil(u_edge))), 0);
  EXPECT_GT(depth_mm.at<uint16_t>(v, static_cast<int>(u_edge) - 10), 0);
  EXPECT_GT(depth_mm.at<uint16_t>(v, static_cast<int>(u_edge) + 10), 0);
  EXPECT_GT(depth_mm.at<uint16_t>(240, 320), 0);
}

TEST(DepthSensorTest, SpeckleRate) {
  const PinholeCamera camera = PinholeCamera::Carmine();
  DepthSensor::Options options = NoDropouts();
  options.speckle_dropout_probability = 0.01;
  const cv::Mat depth_mm = DepthSensor::Create(options)
                               .value()
                               .Measure(RenderPlane(LookingDown(1.0)), camera, 11u)
                               .value();
  const int dropped = 640 * 480 - cv::countNonZero(depth_mm);
  EXPECT_NEAR(dropped, 3072, 300);  // binomial sd ~55
}

TEST(DepthSensorTest, RejectsBadInput) {
  DepthSensor::Options options;
  options.min_depth_m = 2.0;
  options.max_depth_m = 1.0;
  EXPECT_EQ(DepthSensor::Create(options).status().code(), absl::StatusCode::kInvalidArgument);
  options = DepthSensor::Options();
  options.speckle_dropout_probability = 1.5;
  EXPECT_EQ(DepthSensor::Create(options).status().code(), absl::StatusCode::kInvalidArgument);
  options = DepthSensor::Options();
  options.axial_sigma_base_m = -1;
  EXPECT_EQ(DepthSensor::Create(options).status().code(), absl::StatusCode::kInvalidArgument);
  options = DepthSensor::Options();
  options.grazing_start_rad = 1.5;
  options.grazing_full_rad = 1.4;
  EXPECT_EQ(DepthSensor::Create(options).status().code(), absl::StatusCode::kInvalidArgument);

  const DepthSensor sensor = DepthSensor::Create(DepthSensor::Options()).value();
  const PinholeCamera camera = PinholeCamera::Carmine();
  std::mt19937 rng(1);
  const cv::Mat depth(480, 640, CV_32FC1, cv::Scalar(1.0));
  const cv::Mat normals(480, 640, CV_32FC3, cv::Scalar(0, 0, -1));
  EXPECT_TRUE(sensor.Measure(depth, normals, camera, &rng).ok());
  EXPECT_EQ(sensor.Measure(depth, normals, camera, nullptr).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(sensor.Measure(cv::Mat(480, 640, CV_64FC1), normals, camera, &rng).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(sensor.Measure(depth, cv::Mat(240, 320, CV_32FC3), camera, &rng).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(sensor.Measure(RenderOutput(), camera, &rng).status().code(),
            absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace don::sim
