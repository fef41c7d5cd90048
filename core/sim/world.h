#pragma once
// The simulated world: a textured table, objects resting on it (posed and deformed), and a
// directional light. It renders RGB, depth and per-pixel ground truth through the Embree
// renderer.
//
// Frames: W is the robot base frame (z up, metres). The table top is the plane z = 0, a
// rectangle centred at `table_centre_W`. Each object has a pose X_WO whose origin lies on the
// table (objects rest on their bottom face, see mesh.h) and a non-rigid Deformation applied in O
// before posing. Instance id 0 is the table (and the empty background); objects get ids 1..N in
// the order they were added.
//
// Not thread-safe for mutation; Render() and CastRay() may be called concurrently between
// mutations. Call Commit() after changing objects (it rebuilds the ray-casting scene).

#include <filesystem>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/geometry/camera.h"
#include "core/geometry/rigid_transform.h"
#include "core/sim/deformation.h"
#include "core/sim/mesh.h"
#include "core/sim/renderer.h"

namespace don::sim {

struct PlacedObject {
  int instance_id = 0;
  std::shared_ptr<const ObjectModel> model;
  geometry::RigidTransform X_WO = geometry::RigidTransform::Identity();
  Deformation deformation;
};

struct WorldOptions {
  Eigen::Vector3d table_centre_W = Eigen::Vector3d(0.6, 0.0, 0.0);
  double table_length_x_m = 2.0;
  double table_length_y_m = 1.6;
  /// The region objects are placed in, a square around the table centre (half side, metres).
  double workspace_half_size_m = 0.25;
  uint32_t table_texture_seed = 1;
};

class SimWorld {
 public:
  static absl::StatusOr<std::unique_ptr<SimWorld>> Create(const WorldOptions& options = {});

  const WorldOptions& options() const { return options_; }
  /// The point cameras look at: the centre of the placement workspace, on the table.
  Eigen::Vector3d workspace_centre_W() const { return options_.table_centre_W; }

  /// Adds an object at X_WO (its origin must be on the table, z = 0). Returns its instance id.
  absl::StatusOr<int> AddObject(std::shared_ptr<const ObjectModel> model,
                                const geometry::RigidTransform& X_WO,
                                const Deformation& deformation = {});
  void ClearObjects() { objects_.clear(); renderer_.reset(); }
  const std::vector<PlacedObject>& objects() const { return objects_; }

  /// Places `models` at random non-overlapping positions and yaws in the workspace, each with a
  /// random deformation of the given strength (0 = rigid). Replaces the current objects.
  absl::Status PlaceRandomly(const std::vector<std::shared_ptr<const ObjectModel>>& models,
                             double deformation_strength, std::mt19937* rng);

  const Lighting& lighting() const { return lighting_; }
  void set_lighting(const Lighting& lighting) { lighting_ = lighting; }
  /// A random light: direction within 60 degrees of vertical, intensity and ambient varied,
  /// slightly tinted.
  static Lighting RandomLighting(std::mt19937* rng);

  /// Rebuilds the ray-casting scene from the current objects.
  absl::Status Commit();

  /// Renders a frame. FAILED_PRECONDITION if Commit() has not run since the last change.
  absl::StatusOr<RenderOutput> Render(const geometry::PinholeCamera& camera,
                                      const geometry::RigidTransform& X_WC) const;
  absl::Status RenderInto(const geometry::PinholeCamera& camera,
                          const geometry::RigidTransform& X_WC, RenderOutput* output) const;
  Renderer::Hit CastRay(const Eigen::Vector3d& origin_W, const Eigen::Vector3d& direction_W) const;

  /// The deformed, posed vertices of an object in W (vertex i is model vertex i).
  std::vector<Eigen::Vector3f> ObjectVertices_W(const PlacedObject& object) const;

  /// Writes the world description (objects, poses, deformations, lighting) as YAML. This is
  /// simulator ground truth: it belongs in a scene's ground_truth/ folder.
  absl::Status WriteDescription(const std::filesystem::path& path) const;

 private:
  explicit SimWorld(const WorldOptions& options);

  WorldOptions options_;
  std::shared_ptr<const TriangleMesh> table_mesh_;
  std::vector<PlacedObject> objects_;
  Lighting lighting_;
  std::unique_ptr<Renderer> renderer_;
};

/// A procedural wood-like table texture (CV_8UC3 RGB), deterministic for a seed.
cv::Mat MakeTableTexture(int size_px, uint32_t seed);

}  // namespace don::sim
