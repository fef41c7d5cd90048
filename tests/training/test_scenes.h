#pragma once
// Test fixture: small simulated scenes in the processed DON layout.
//
// The "rendered depth" and masks written here come from the simulator's noiseless depth and
// instance ids, standing in for the fusion pipeline's output so that training tests don't
// depend on fusion. Only tests do this; the product trains on fusion output.

#include <filesystem>
#include <random>

#include "core/robot/scan.h"
#include "core/sim_robot/sim_robot.h"
#include "core/scene/scene_log.h"
#include "core/sim/ground_truth.h"

namespace don::training::testing {

inline std::shared_ptr<sim::ObjectModel> MakeTexturedBox() {
  auto model = std::make_shared<sim::ObjectModel>();
  model->name = "box";
  sim::TriangleMesh& mesh = model->mesh;
  const float sx = 0.12f, sy = 0.08f, sz = 0.06f;
  const int faces[6][4] = {{0, 2, 3, 1}, {4, 5, 7, 6}, {0, 1, 5, 4},
                           {2, 6, 7, 3}, {0, 4, 6, 2}, {1, 3, 7, 5}};
  for (const auto& f : faces) {
    const int base = static_cast<int>(mesh.vertices.size());
    const float uv[4][2] = {{0, 0}, {1, 0}, {1, 1}, {0, 1}};
    for (int k = 0; k < 4; ++k) {
      const int i = f[k];
      mesh.vertices.emplace_back((i & 1 ? 0.5f : -0.5f) * sx, (i & 2 ? 0.5f : -0.5f) * sy,
                                 (i & 4 ? 1.f : 0.f) * sz);
      mesh.uvs.emplace_back(uv[k][0], uv[k][1]);
    }
    mesh.triangles.emplace_back(base, base + 1, base + 2);
    mesh.triangles.emplace_back(base, base + 2, base + 3);
  }
  mesh.triangle_materials.assign(mesh.triangles.size(), 0);
  sim::Material material;
  material.diffuse_rgb = Eigen::Vector3f(1, 1, 1);
  auto texture = std::make_shared<cv::Mat>(32, 32, CV_8UC3);
  cv::theRNG().state = 5;
  cv::randu(*texture, 0, 255);
  material.texture = texture;
  mesh.materials.push_back(material);
  return model;
}

/// Writes `count` scenes of a box under `root` at the given camera scale; returns their paths.
inline std::vector<std::filesystem::path> MakeProcessedScenes(const std::filesystem::path& root,
                                                              int count, double camera_scale,
                                                              double duration_s = 4.0) {
  std::vector<std::filesystem::path> scenes;
  auto world = sim::SimWorld::Create().value();
  robot::SimRobotOptions options;
  options.camera = geometry::PinholeCamera::Carmine().Scaled(camera_scale);
  auto robot = robot::SimRobot::Create(std::move(world), options).value();
  std::mt19937 rng(11);
  for (int s = 0; s < count; ++s) {
    if (!robot->world().PlaceRandomly({MakeTexturedBox()}, 0.3, &rng).ok()) return {};
    if (!robot->world().Commit().ok()) return {};
    robot::ScanTrajectoryOptions trajectory;
    trajectory.duration_s = duration_s;
    trajectory.target_W = robot->world().workspace_centre_W();
    const auto poses = robot::MakeScanTrajectory(trajectory, &rng);
    const auto dir = root / ("scene_" + std::to_string(s));
    std::filesystem::remove_all(dir);
    auto log = scene::SceneLog::Create(dir, robot->camera()).value();
    if (!robot->world().WriteDescription(log.ground_truth_dir() / "world.yaml").ok()) return {};
    auto summary = robot::ScanScene(
        *robot, poses, {}, &log, [&](int index, const robot::RgbdFrame&, int, int) {
          const sim::RenderOutput& truth = robot->last_ground_truth();
          cv::Mat depth_mm, mask;
          truth.depth_m.convertTo(depth_mm, CV_16UC1, 1000.0);
          mask = truth.instance > 0;
          mask /= 255;
          absl::Status status = sim::WriteGroundTruthFrame(log.ground_truth_dir(), index, truth);
          if (!status.ok()) return status;
          status = log.WriteRenderedDepthMm(index, depth_mm);
          if (!status.ok()) return status;
          return log.WriteMask(index, mask);
        });
    if (!summary.ok()) return {};
    scenes.push_back(dir);
  }
  return scenes;
}

}  // namespace don::training::testing
