#pragma once
// Ray-cast renderer of the simulated RGBD camera, with per-pixel ground truth.
//
// What it is for: the simulator renders what the robot's camera sees (RGB, ideal depth) and what
// only the simulator knows (which object each pixel shows and which point of the object's
// *undeformed* surface that is). It knows nothing about object libraries or worlds: it takes
// triangle meshes already posed and deformed in the world frame.
//
// Frames and units:
//   W  world; every RenderInstance::vertices_W and the camera pose X_WC are in W, metres.
//   C  camera, OpenCV convention (x right, y down, z forward); see geometry/camera.h.
//   O  an object's own frame: TriangleMesh::vertices are the REST (undeformed) positions in O.
// Images: (u, v) = (column, row), pixel centres at integer coordinates; each pixel casts one ray
// through its centre (no anti-aliasing, so depth and ground truth are exact per pixel).
//
// Shading model (textured Lambertian under one directional light plus ambient):
//   albedo = material.diffuse_rgb * texture(s, t)   (bilinear, uv wrap = repeat; trilinear over a
//            mip chain when the texture is minified, see TextureFilter)
//   rgb    = albedo * (ambient + intensity * max(0, n_s . l) * visibility) * light colour
// where n_s is the smooth (area-weighted per-vertex) normal of the deformed mesh, l the unit
// direction to the light and visibility 0 or 1 from a shadow ray (when Lighting::shadows).
// Texture images are 8-bit sRGB-encoded and decoded to linear before shading; the linear result
// is clamped to [0, 1] and sRGB-encoded to 8 bits. Material::diffuse_rgb is linear (mesh.h).
//
// Ground truth: surface_O is the hit's barycentric interpolation of the triangle's REST vertices,
// so a physical point of an object keeps its surface_O across deformed and moved renders
// (vertex i of vertices_W is the same physical point as mesh->vertices[i]).
//
// Thread safety: a Renderer is immutable after Create(); Render(), RenderInto() and CastRay() may
// be called concurrently from several threads. Each Render() itself uses Options::num_threads
// threads over image tiles.

#include <cstdint>
#include <memory>
#include <vector>

#include "Eigen/Core"
#include "Eigen/Geometry"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/geometry/camera.h"
#include "core/geometry/rigid_transform.h"
#include "core/sim/mesh.h"
#include "opencv2/core.hpp"

namespace don::sim {

/// One mesh of the rendered scene, posed and deformed in W.
struct RenderInstance {
  /// 0 = table / background (no ground truth); >= 1 an object (at most 65535, unique).
  int instance_id = 0;
  /// Triangles, uvs and materials. mesh->vertices are the REST positions in the object frame O.
  std::shared_ptr<const TriangleMesh> mesh;
  /// Posed and deformed positions in W, metres: one per mesh vertex, in the same order.
  std::vector<Eigen::Vector3f> vertices_W;
};

/// One directional light plus ambient light.
struct Lighting {
  /// Direction from the scene toward the light, in W (normalised inside; must not be zero).
  Eigen::Vector3d direction_to_light_W = {0.3, 0.2, 1.0};
  double intensity = 0.8;                    ///< directional term, linear, >= 0
  double ambient = 0.3;                      ///< ambient term, linear, >= 0
  Eigen::Vector3d colour = {1.0, 1.0, 1.0};  ///< light colour (linear RGB), multiplies both terms
  /// Shadow rays toward the directional light (adds one occlusion ray per lit pixel).
  bool shadows = true;
  /// Linear RGB of pixels whose ray hits nothing.
  Eigen::Vector3d background_rgb = {0.0, 0.0, 0.0};
};

/// Images of one render, all camera-sized (height x width).
struct RenderOutput {
  cv::Mat rgb;       ///< CV_8UC3, RGB channel order (not OpenCV's BGR), sRGB-encoded
  cv::Mat depth_m;   ///< CV_32FC1, z in C (not ray length), metres; 0 where nothing is hit
  cv::Mat instance;  ///< CV_16UC1, instance_id of the hit; 0 for table / background / nothing
  /// CV_32FC3, (x, y, z) of the hit on the UNDEFORMED surface in the object's frame O, metres;
  /// NaN where instance == 0.
  cv::Mat surface_O;
  /// CV_32FC3, unit geometric normal in C facing the camera (n . ray < 0); zero where nothing.
  cv::Mat normal_C;
};

class Renderer {
 public:
  /// How textures are sampled. Mip-mapping picks the level of detail from the pixel's footprint
  /// on the surface (ray length / f, stretched by 1 / sqrt(cos theta) on slopes): it
  /// anti-aliases minified textures as a real camera's pixel integration does, and keeps
  /// texture reads cache-friendly. Mip levels are box-filtered in linear light.
  enum class TextureFilter {
    kBilinear,       ///< bilinear lookup of the full-resolution texture (aliases when minified)
    kNearestMipmap,  ///< bilinear lookup in the nearest mip level (cheaper; level seams)
    kTrilinear,      ///< bilinear in the two nearest levels, blended (default)
  };

  struct Options {
    /// Threads per Render() call (tiles of the image); 0 = std::thread::hardware_concurrency().
    int num_threads = 0;
    TextureFilter texture_filter = TextureFilter::kTrilinear;
  };

  /// Result of CastRay().
  struct Hit {
    bool hit = false;
    double distance_m = 0;  ///< along the (normalised) direction, from origin_W
    int instance_id = 0;    ///< of the hit mesh
    Eigen::Vector3d p_W = Eigen::Vector3d::Zero();       ///< hit point in W
    Eigen::Vector3d normal_W = Eigen::Vector3d::Zero();  ///< unit geometric normal facing the ray
    /// Hit point on the rest surface in O (for instance 0 too: its mesh's own frame).
    Eigen::Vector3d p_O_rest = Eigen::Vector3d::Zero();
  };

  /// Builds the ray-tracing scene. INVALID_ARGUMENT when `instances` is empty, or an instance
  /// has no mesh or no triangles, a vertices_W count different from mesh->vertices, non-finite
  /// vertices, triangle indices out of range, uvs/materials that do not match the triangles, a
  /// texture that is not CV_8UC3, or an instance_id outside [0, 65535] or repeated (ids >= 1).
  static absl::StatusOr<std::unique_ptr<Renderer>> Create(std::vector<RenderInstance> instances);
  static absl::StatusOr<std::unique_ptr<Renderer>> Create(std::vector<RenderInstance> instances,
                                                          const Options& options);
  ~Renderer();
  Renderer(const Renderer&) = delete;
  Renderer& operator=(const Renderer&) = delete;

  /// Renders one frame seen by `camera` at pose X_WC. INVALID_ARGUMENT on a non-finite pose or
  /// lighting (zero light direction, negative intensities).
  absl::StatusOr<RenderOutput> Render(const geometry::PinholeCamera& camera,
                                      const geometry::RigidTransform& X_WC,
                                      const Lighting& lighting) const;

  /// Like Render(), but writes into `output`, reusing its images when they already have the
  /// right size and type (fresh memory is slow on this VM: reuse buffers in capture loops).
  absl::Status RenderInto(const geometry::PinholeCamera& camera,
                          const geometry::RigidTransform& X_WC, const Lighting& lighting,
                          RenderOutput* output) const;

  /// Casts one ray from origin_W along direction_W (any non-zero length) and returns the
  /// nearest hit with distance > 0; hit == false for a miss or a zero / non-finite direction.
  Hit CastRay(const Eigen::Vector3d& origin_W, const Eigen::Vector3d& direction_W) const;

  int num_instances() const;
  int64_t num_triangles() const;

 private:
  struct Impl;
  explicit Renderer(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace don::sim
