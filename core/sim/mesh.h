#pragma once
// Triangle meshes and object models of the simulated world.
//
// Frames and units: an ObjectModel's vertices are in its object frame O, in metres, z up, with
// the origin at the centre of the bottom face of its bounding box, so that X_WO with z = table
// height rests the object on the table. Texture coordinates follow the OBJ convention: (s, t) in
// [0, 1] with t = 0 at the *bottom* row of the texture image. Texture images are CV_8UC3 in RGB
// channel order (not OpenCV's BGR).
//
// Vertex identity: vertex i of a posed or deformed copy of a mesh is the same physical point as
// vertex i of the model, which is what ground-truth correspondences are built on.

#include <memory>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "Eigen/Geometry"
#include "opencv2/core.hpp"

namespace don::sim {

/// A Lambertian material: a diffuse colour, optionally modulated by a texture image.
struct Material {
  std::string name;
  Eigen::Vector3f diffuse_rgb = Eigen::Vector3f(0.7f, 0.7f, 0.7f);  ///< linear, in [0, 1]
  std::shared_ptr<const cv::Mat> texture;  ///< CV_8UC3 RGB, or null for a plain colour
};

struct TriangleMesh {
  std::vector<Eigen::Vector3f> vertices;   ///< metres
  std::vector<Eigen::Vector2f> uvs;        ///< empty, or one (s, t) per vertex
  std::vector<Eigen::Vector3i> triangles;  ///< vertex indices, counter-clockwise = front
  std::vector<int> triangle_materials;     ///< one index into `materials` per triangle
  std::vector<Material> materials;         ///< at least one when there are triangles

  Eigen::AlignedBox3f Bounds() const {
    Eigen::AlignedBox3f box;
    for (const auto& v : vertices) box.extend(v);
    return box;
  }
  bool HasTexture() const {
    for (const auto& m : materials)
      if (m.texture) return true;
    return false;
  }
};

/// An object of the library: a named, categorised mesh in its rest (undeformed) shape.
struct ObjectModel {
  std::string name;      ///< unique in the library, e.g. "sneakers"
  std::string category;  ///< e.g. "shoe", "hat", "mug", "plush", "other"
  std::string source;    ///< where it came from, e.g. "sweethome3d-furniture:.../Sneakers"
  TriangleMesh mesh;     ///< object frame O (see the file comment)
};

}  // namespace don::sim
