#pragma once
// Procedural meshes shared by tests.

#include <cmath>
#include <memory>

#include "core/sim/mesh.h"

namespace don::testing {

/// A vertical 24-gon prism resting on z = 0: radius 2.5 cm, height 8 cm, grey, with a top cap.
inline std::shared_ptr<sim::ObjectModel> MakeCylinder() {
  auto model = std::make_shared<sim::ObjectModel>();
  model->name = "test_cylinder";
  model->category = "other";
  sim::TriangleMesh& mesh = model->mesh;
  const int sides = 24;
  const float radius = 0.025f, height = 0.08f;
  for (int ring = 0; ring <= 8; ++ring) {
    for (int s = 0; s < sides; ++s) {
      const float angle = 2.f * static_cast<float>(M_PI) * s / sides;
      mesh.vertices.emplace_back(radius * std::cos(angle), radius * std::sin(angle),
                                 height * ring / 8.f);
    }
  }
  for (int ring = 0; ring < 8; ++ring) {
    for (int s = 0; s < sides; ++s) {
      const int a = ring * sides + s, b = ring * sides + (s + 1) % sides;
      mesh.triangles.emplace_back(a, b, b + sides);
      mesh.triangles.emplace_back(a, b + sides, a + sides);
    }
  }
  const int top_centre = static_cast<int>(mesh.vertices.size());
  mesh.vertices.emplace_back(0.f, 0.f, height);
  for (int s = 0; s < sides; ++s) {
    mesh.triangles.emplace_back(8 * sides + s, 8 * sides + (s + 1) % sides, top_centre);
  }
  mesh.triangle_materials.assign(mesh.triangles.size(), 0);
  mesh.materials.push_back(sim::Material{});
  return model;
}

}  // namespace don::testing
