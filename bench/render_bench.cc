// Renderer and depth-sensor throughput on a 640x480 Carmine frame: a textured table (2 triangles)
// and a procedurally made object of ~30k triangles (a deformed, textured UV sphere, so the bench
// does not depend on the object library).
//
// Prints Google Benchmark's table, then one line
//   RESULT render_ms_per_frame=<ms> render_no_shadows_ms_per_frame=<ms> ...
// from its own timing of RGB + depth + ground-truth frames with shadows (buffers reused, as in a
// capture loop). Set DON_RENDER_BENCH_PNG=/path/frame.png to also write one RGB frame.

#include <benchmark/benchmark.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <memory>
#include <random>
#include <vector>

#include "core/geometry/camera.h"
#include "core/geometry/rigid_transform.h"
#include "core/sim/depth_sensor.h"
#include "core/sim/renderer.h"
#include "opencv2/imgcodecs.hpp"
#include "opencv2/imgproc.hpp"

namespace {

using don::geometry::PinholeCamera;
using don::geometry::RigidTransform;
using don::sim::DepthSensor;
using don::sim::Lighting;
using don::sim::Material;
using don::sim::Renderer;
using don::sim::RenderInstance;
using don::sim::RenderOutput;
using don::sim::TriangleMesh;

constexpr double kTableHeight_m = 0.0;
constexpr double kObjectRadius_m = 0.09;

// A colourful procedural texture: hue stripes, a checker and a little noise (RGB order).
std::shared_ptr<cv::Mat> ObjectTexture(int size) {
  auto texture = std::make_shared<cv::Mat>(size, size, CV_8UC3);
  std::mt19937 rng(3);
  std::uniform_int_distribution<int> noise(-12, 12);
  for (int y = 0; y < size; ++y) {
    for (int x = 0; x < size; ++x) {
      const double s = static_cast<double>(x) / size, t = static_cast<double>(y) / size;
      const bool checker = (static_cast<int>(s * 16) + static_cast<int>(t * 8)) % 2 == 0;
      const double r = 0.5 + 0.5 * std::sin(2 * M_PI * 3 * s);
      const double g = 0.5 + 0.5 * std::sin(2 * M_PI * (2 * t + s));
      const double b = checker ? 0.9 : 0.2;
      cv::Vec3b& px = texture->at<cv::Vec3b>(y, x);
      px[0] = cv::saturate_cast<uint8_t>(255 * r + noise(rng));
      px[1] = cv::saturate_cast<uint8_t>(255 * g + noise(rng));
      px[2] = cv::saturate_cast<uint8_t>(255 * b + noise(rng));
    }
  }
  return texture;
}

// Wood-like table texture.
std::shared_ptr<cv::Mat> TableTexture(int size) {
  auto texture = std::make_shared<cv::Mat>(size, size, CV_8UC3);
  for (int y = 0; y < size; ++y) {
    for (int x = 0; x < size; ++x) {
      // Periodic over the image, so that the repeated texture has no seams.
      const double k = 2 * M_PI / size;
      const double grain = 0.5 + 0.5 * std::sin(24 * k * x + 4 * std::sin(2 * k * y));
      texture->at<cv::Vec3b>(y, x) =
          cv::Vec3b(static_cast<uint8_t>(150 + 60 * grain), static_cast<uint8_t>(100 + 40 * grain),
                    static_cast<uint8_t>(60 + 20 * grain));
    }
  }
  return texture;
}

// UV sphere with `rings` x `segments` quads (2 triangles each), seam vertices duplicated for uvs,
// radially deformed; resting on the table (z >= 0 in O).
std::shared_ptr<TriangleMesh> DeformedSphere(int rings, int segments) {
  auto mesh = std::make_shared<TriangleMesh>();
  for (int i = 0; i <= rings; ++i) {
    const double theta = M_PI * i / rings;  // from the top pole
    for (int j = 0; j <= segments; ++j) {
      const double phi = 2 * M_PI * j / segments;
      const double r = kObjectRadius_m * (1 + 0.12 * std::sin(3 * theta) * std::cos(2 * phi) +
                                          0.05 * std::sin(7 * phi) * std::sin(theta));
      mesh->vertices.emplace_back(static_cast<float>(r * std::sin(theta) * std::cos(phi)),
                                  static_cast<float>(0.8 * r * std::sin(theta) * std::sin(phi)),
                                  static_cast<float>(kObjectRadius_m * 1.2 + r * std::cos(theta)));
      mesh->uvs.emplace_back(static_cast<float>(j) / segments, 1.f - static_cast<float>(i) / rings);
    }
  }
  const int row = segments + 1;
  for (int i = 0; i < rings; ++i) {
    for (int j = 0; j < segments; ++j) {
      const int a = i * row + j, b = a + 1, c = a + row + 1, d = a + row;
      // Counter-clockwise seen from outside.
      mesh->triangles.emplace_back(a, d, c);
      mesh->triangles.emplace_back(a, c, b);
    }
  }
  mesh->triangle_materials.assign(mesh->triangles.size(), 0);
  Material material;
  material.name = "procedural";
  material.diffuse_rgb = Eigen::Vector3f(0.9f, 0.9f, 0.9f);
  material.texture = ObjectTexture(1024);
  mesh->materials = {material};
  return mesh;
}

std::shared_ptr<TriangleMesh> Table() {
  auto mesh = std::make_shared<TriangleMesh>();
  const float h = 0.6f, z = static_cast<float>(kTableHeight_m);
  mesh->vertices = {{-h, -h, z}, {h, -h, z}, {h, h, z}, {-h, h, z}};
  mesh->uvs = {{0, 0}, {3, 0}, {3, 3}, {0, 3}};
  mesh->triangles = {{0, 1, 2}, {0, 2, 3}};
  mesh->triangle_materials = {0, 0};
  Material material;
  material.name = "table";
  material.texture = TableTexture(512);
  material.diffuse_rgb = Eigen::Vector3f(1, 1, 1);
  mesh->materials = {material};
  return mesh;
}

struct Scene {
  std::vector<RenderInstance> instances;
  std::unique_ptr<Renderer> renderer;
  std::unique_ptr<Renderer> renderer_nearest_mipmap;
  std::unique_ptr<Renderer> renderer_bilinear;  // no mip-mapping
  std::vector<RigidTransform> views;
};

const Scene& TheScene() {
  static const Scene* scene = [] {
    auto* s = new Scene;
    RenderInstance table;
    table.instance_id = 0;
    table.mesh = Table();
    table.vertices_W = table.mesh->vertices;
    RenderInstance object;
    object.instance_id = 1;
    object.mesh = DeformedSphere(100, 150);  // 30,000 triangles
    RigidTransform X_WO = RigidTransform::Identity();
    X_WO.linear() = Eigen::AngleAxisd(0.5, Eigen::Vector3d::UnitZ()).toRotationMatrix();
    X_WO.translation() = Eigen::Vector3d(0.02, -0.01, kTableHeight_m);
    for (const auto& p : object.mesh->vertices) {
      object.vertices_W.push_back((X_WO * p.cast<double>()).cast<float>());
    }
    s->instances = {table, object};
    s->renderer = Renderer::Create(s->instances).value();
    Renderer::Options options;
    options.texture_filter = Renderer::TextureFilter::kNearestMipmap;
    s->renderer_nearest_mipmap = Renderer::Create(s->instances, options).value();
    options.texture_filter = Renderer::TextureFilter::kBilinear;
    s->renderer_bilinear = Renderer::Create(s->instances, options).value();
    // An orbit of views gazing at the object, 0.5-0.7 m away (as in the scan pattern).
    for (int k = 0; k < 16; ++k) {
      const double azimuth = 2 * M_PI * k / 16, elevation = 0.6 + 0.3 * std::sin(k);
      const double distance = 0.6 + 0.1 * std::cos(1.7 * k);
      const Eigen::Vector3d eye(distance * std::cos(elevation) * std::cos(azimuth),
                                distance * std::cos(elevation) * std::sin(azimuth),
                                kTableHeight_m + distance * std::sin(elevation));
      s->views.push_back(don::geometry::LookAt(eye, {0.02, -0.01, kTableHeight_m + 0.1}));
    }
    return s;
  }();
  return *scene;
}

void BM_RenderFrame(benchmark::State& state) {
  const Scene& scene = TheScene();
  const PinholeCamera camera = PinholeCamera::Carmine();
  Lighting lighting;
  lighting.shadows = state.range(0) != 0;
  // filter: 2 trilinear (default), 1 nearest mip level, 0 bilinear without mip-mapping.
  const Renderer& renderer = state.range(1) == 2   ? *scene.renderer
                             : state.range(1) == 1 ? *scene.renderer_nearest_mipmap
                                                   : *scene.renderer_bilinear;
  RenderOutput output;
  size_t k = 0;
  for (auto _ : state) {
    const auto status =
        renderer.RenderInto(camera, scene.views[k++ % scene.views.size()], lighting, &output);
    if (!status.ok()) state.SkipWithError(std::string(status.message()).c_str());
    benchmark::DoNotOptimize(output.rgb.data);
  }
  state.counters["Mrays/s"] = benchmark::Counter(
      static_cast<double>(state.iterations()) * camera.width() * camera.height() / 1e6,
      benchmark::Counter::kIsRate);
}
BENCHMARK(BM_RenderFrame)
    ->ArgNames({"shadows", "filter"})
    ->Args({0, 2})
    ->Args({1, 2})
    ->Args({1, 1})
    ->Args({1, 0})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// Render() allocates fresh images each frame (first touch of fresh pages is slow on this VM).
void BM_RenderFrameFreshBuffers(benchmark::State& state) {
  const Scene& scene = TheScene();
  const PinholeCamera camera = PinholeCamera::Carmine();
  size_t k = 0;
  for (auto _ : state) {
    auto output = scene.renderer->Render(camera, scene.views[k++ % scene.views.size()], Lighting());
    benchmark::DoNotOptimize(output);
  }
}
BENCHMARK(BM_RenderFrameFreshBuffers)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_DepthSensor(benchmark::State& state) {
  const Scene& scene = TheScene();
  const PinholeCamera camera = PinholeCamera::Carmine();
  const RenderOutput render = scene.renderer->Render(camera, scene.views[0], Lighting()).value();
  const DepthSensor sensor = DepthSensor::Create(DepthSensor::Options()).value();
  std::mt19937 rng(1);
  for (auto _ : state) {
    auto depth_mm = sensor.Measure(render, camera, &rng);
    benchmark::DoNotOptimize(depth_mm);
  }
}
BENCHMARK(BM_DepthSensor)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_CreateScene(benchmark::State& state) {
  const Scene& scene = TheScene();
  for (auto _ : state) {
    auto renderer = Renderer::Create(scene.instances);
    benchmark::DoNotOptimize(renderer);
  }
}
BENCHMARK(BM_CreateScene)->Unit(benchmark::kMillisecond)->UseRealTime();

struct Timing {
  double wall_ms;  // mean wall time per frame
  double cpu_ms;   // mean CPU time of the whole process (all threads) per frame
};

double ProcessCpuMs() {
  timespec t;
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
  return t.tv_sec * 1e3 + t.tv_nsec * 1e-6;
}

// Per-frame timing over `frames` frames after a warm-up, buffers reused.
Timing MeanFrameMs(bool shadows, int frames) {
  const Scene& scene = TheScene();
  const PinholeCamera camera = PinholeCamera::Carmine();
  Lighting lighting;
  lighting.shadows = shadows;
  RenderOutput output;
  for (int i = 0; i < 3; ++i) {
    (void)scene.renderer->RenderInto(camera, scene.views[i], lighting, &output);
  }
  const double cpu_start = ProcessCpuMs();
  const auto start = std::chrono::steady_clock::now();
  for (int i = 0; i < frames; ++i) {
    (void)scene.renderer->RenderInto(camera, scene.views[i % scene.views.size()], lighting,
                                     &output);
  }
  const auto stop = std::chrono::steady_clock::now();
  return {std::chrono::duration<double, std::milli>(stop - start).count() / frames,
          (ProcessCpuMs() - cpu_start) / frames};
}

double MeanDepthSensorMs(int frames) {
  const Scene& scene = TheScene();
  const PinholeCamera camera = PinholeCamera::Carmine();
  const RenderOutput render = scene.renderer->Render(camera, scene.views[0], Lighting()).value();
  const DepthSensor sensor = DepthSensor::Create(DepthSensor::Options()).value();
  std::mt19937 rng(1);
  (void)sensor.Measure(render, camera, &rng);
  const auto start = std::chrono::steady_clock::now();
  for (int i = 0; i < frames; ++i) (void)sensor.Measure(render, camera, &rng);
  const auto stop = std::chrono::steady_clock::now();
  return std::chrono::duration<double, std::milli>(stop - start).count() / frames;
}

}  // namespace

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();

  if (const char* png = std::getenv("DON_RENDER_BENCH_PNG")) {
    const Scene& scene = TheScene();
    const RenderOutput out =
        scene.renderer->Render(PinholeCamera::Carmine(), scene.views[1], Lighting()).value();
    cv::Mat bgr;
    cv::cvtColor(out.rgb, bgr, cv::COLOR_RGB2BGR);
    cv::imwrite(png, bgr);
  }

  // Wall time is what the budget is about; CPU time (all threads) tells a busy machine apart.
  const Timing shadows = MeanFrameMs(true, 60);
  const Timing no_shadows = MeanFrameMs(false, 60);
  const double depth_ms = MeanDepthSensorMs(20);
  std::printf(
      "RESULT render_ms_per_frame=%.2f render_cpu_ms_per_frame=%.2f "
      "render_no_shadows_ms_per_frame=%.2f render_no_shadows_cpu_ms_per_frame=%.2f "
      "depth_sensor_ms_per_frame=%.2f object_triangles=%lld\n",
      shadows.wall_ms, shadows.cpu_ms, no_shadows.wall_ms, no_shadows.cpu_ms, depth_ms,
      static_cast<long long>(TheScene().renderer->num_triangles() - 2));
  return 0;
}
