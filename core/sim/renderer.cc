#include "core/sim/renderer.h"

#include <embree3/rtcore.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <limits>
#include <map>
#include <mutex>
#include <set>
#include <thread>
#include <utility>

#include "absl/strings/str_format.h"
#include "core/common/status_macros.h"
#include "opencv2/imgproc.hpp"

namespace don::sim {
namespace {

// Packets are 4x4 pixel blocks (coherent primary rays); tiles are groups of packets that the
// worker threads take from a shared counter.
constexpr int kPacketSide = 4;
constexpr int kTileSide = 16;
// Shadow rays start this far off the surface (along the facing geometric normal), metres.
constexpr float kShadowOffset_m = 1e-4f;

// ---- sRGB <-> linear ---------------------------------------------------------------------------
// IEC 61966-2-1: linear = ((c + 0.055) / 1.055)^2.4 for c > 0.04045, c / 12.92 below.
constexpr int kEncodeSteps = 4096;

struct ColourTables {
  std::array<float, 256> decode;                 // sRGB byte -> linear
  std::array<uint8_t, kEncodeSteps + 1> encode;  // linear in steps of 1/4096 -> sRGB byte
  ColourTables() {
    for (int i = 0; i < 256; ++i) {
      const double c = i / 255.0;
      decode[i] = static_cast<float>(c <= 0.04045 ? c / 12.92 : std::pow((c + 0.055) / 1.055, 2.4));
    }
    for (int i = 0; i <= kEncodeSteps; ++i) {
      const double l = static_cast<double>(i) / kEncodeSteps;
      const double c = l <= 0.0031308 ? 12.92 * l : 1.055 * std::pow(l, 1 / 2.4) - 0.055;
      encode[i] = static_cast<uint8_t>(std::clamp(std::lround(c * 255.0), 0L, 255L));
    }
  }
};

const ColourTables& Tables() {
  static const ColourTables tables;
  return tables;
}

inline uint8_t EncodeSrgb(float linear) {
  // NaN-safe clamp: !(x > 0) also catches NaN.
  if (!(linear > 0.f)) return 0;
  if (linear >= 1.f) return 255;
  return Tables().encode[static_cast<int>(linear * kEncodeSteps + 0.5f)];
}

// ---- Embree device (one per process; Embree devices are thread-safe) ---------------------------
RTCDevice SharedDevice() {
  static RTCDevice device = [] {
    RTCDevice d = rtcNewDevice(nullptr);
    return d;
  }();
  return device;
}

std::string EmbreeErrorString(RTCError error) {
  switch (error) {
    case RTC_ERROR_NONE:
      return "none";
    case RTC_ERROR_UNKNOWN:
      return "unknown";
    case RTC_ERROR_INVALID_ARGUMENT:
      return "invalid argument";
    case RTC_ERROR_INVALID_OPERATION:
      return "invalid operation";
    case RTC_ERROR_OUT_OF_MEMORY:
      return "out of memory";
    case RTC_ERROR_UNSUPPORTED_CPU:
      return "unsupported CPU";
    case RTC_ERROR_CANCELLED:
      return "cancelled";
  }
  return "code " + std::to_string(static_cast<int>(error));
}

// A texture's mip chain: level 0 is the texture itself, each next level half the size down to
// 1x1, box-filtered in linear light (averaging sRGB bytes would darken fine contrast).
using MipChain = std::vector<cv::Mat>;

std::shared_ptr<const MipChain> MakeMipChain(const cv::Mat& texture) {
  auto chain = std::make_shared<MipChain>();
  chain->push_back(texture);  // shares the pixels
  const auto& decode = Tables().decode;
  cv::Mat linear(texture.rows, texture.cols, CV_32FC3);
  for (int y = 0; y < texture.rows; ++y) {
    const uint8_t* in = texture.ptr<uint8_t>(y);
    float* out = linear.ptr<float>(y);
    for (int x = 0; x < 3 * texture.cols; ++x) out[x] = decode[in[x]];
  }
  while (linear.cols > 1 || linear.rows > 1) {
    cv::Mat smaller;
    cv::resize(linear, smaller,
               cv::Size(std::max(1, linear.cols / 2), std::max(1, linear.rows / 2)), 0, 0,
               cv::INTER_AREA);
    linear = smaller;
    cv::Mat level(linear.rows, linear.cols, CV_8UC3);
    for (int y = 0; y < linear.rows; ++y) {
      const float* in = linear.ptr<float>(y);
      uint8_t* out = level.ptr<uint8_t>(y);
      for (int x = 0; x < 3 * linear.cols; ++x) out[x] = EncodeSrgb(in[x]);
    }
    chain->push_back(std::move(level));
  }
  return chain;
}

// Process-wide cache of mip chains, keyed by texture (textures are shared, immutable images:
// scenes rebuilt with the same objects reuse the chains). Entries die with their texture.
std::shared_ptr<const MipChain> CachedMipChain(const std::shared_ptr<const cv::Mat>& texture) {
  struct Entry {
    std::weak_ptr<const cv::Mat> texture;
    std::shared_ptr<const MipChain> chain;
  };
  static std::mutex mutex;
  static std::map<const cv::Mat*, Entry> cache;
  std::lock_guard<std::mutex> lock(mutex);
  for (auto it = cache.begin(); it != cache.end();) {
    it = it->second.texture.expired() ? cache.erase(it) : std::next(it);
  }
  Entry& entry = cache[texture.get()];
  if (!entry.chain) {
    entry.texture = texture;
    entry.chain = MakeMipChain(*texture);
  }
  return entry.chain;
}

using TextureFilter = Renderer::TextureFilter;

struct MaterialData {
  Eigen::Vector3f diffuse_rgb;             // linear
  std::shared_ptr<const cv::Mat> texture;  // CV_8UC3 sRGB, or null
  std::shared_ptr<const MipChain> mips;    // of `texture`, or null
};

struct InstanceData {
  int instance_id = 0;
  std::shared_ptr<const TriangleMesh> mesh;
  std::vector<Eigen::Vector3f> vertices_W;
  std::vector<Eigen::Vector3f> vertex_normals_W;  // unit, area-weighted; zero if degenerate
  std::vector<Eigen::Vector3f> face_normals_W;    // unit, CCW winding; zero if degenerate
  std::vector<MaterialData> materials;
  // Per triangle: log2 of level-0 texels per metre of the deformed surface (textured only).
  std::vector<float> log2_texel_density;
  bool has_uvs = false;
};

// Bilinear texture lookup with repeat wrap; t = 0 is the bottom row (OBJ convention).
Eigen::Vector3f SampleTexture(const cv::Mat& texture, float s, float t) {
  const auto& decode = Tables().decode;
  if (!std::isfinite(s)) s = 0.f;
  if (!std::isfinite(t)) t = 0.f;
  s -= std::floor(s);
  t -= std::floor(t);
  const int width = texture.cols, height = texture.rows;
  const float x = s * width - 0.5f;
  const float y = (1.f - t) * height - 0.5f;
  const float x_floor = std::floor(x), y_floor = std::floor(y);
  const float ax = x - x_floor, ay = y - y_floor;
  int x0 = static_cast<int>(x_floor), y0 = static_cast<int>(y_floor);
  if (x0 < 0) x0 += width;
  if (y0 < 0) y0 += height;
  if (x0 >= width) x0 -= width;
  if (y0 >= height) y0 -= height;
  const int x1 = x0 + 1 == width ? 0 : x0 + 1;
  const int y1 = y0 + 1 == height ? 0 : y0 + 1;
  const uint8_t* row0 = texture.ptr<uint8_t>(y0);
  const uint8_t* row1 = texture.ptr<uint8_t>(y1);
  Eigen::Vector3f out;
  for (int c = 0; c < 3; ++c) {
    const float top = (1.f - ax) * decode[row0[3 * x0 + c]] + ax * decode[row0[3 * x1 + c]];
    const float bottom = (1.f - ax) * decode[row1[3 * x0 + c]] + ax * decode[row1[3 * x1 + c]];
    out[c] = (1.f - ay) * top + ay * bottom;
  }
  return out;
}

bool AllFinite(const Eigen::Vector3f& v) { return v.allFinite(); }

absl::Status ValidateInstance(const RenderInstance& instance, size_t index) {
  if (instance.instance_id < 0 || instance.instance_id > 65535) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "instance %d: instance_id %d outside [0, 65535]", index, instance.instance_id));
  }
  if (!instance.mesh) {
    return absl::InvalidArgumentError(absl::StrFormat("instance %d has no mesh", index));
  }
  const TriangleMesh& mesh = *instance.mesh;
  const size_t num_vertices = mesh.vertices.size();
  if (mesh.triangles.empty()) {
    return absl::InvalidArgumentError(absl::StrFormat("instance %d: mesh has no triangles", index));
  }
  if (instance.vertices_W.size() != num_vertices) {
    return absl::InvalidArgumentError(
        absl::StrFormat("instance %d: %d vertices_W for a mesh of %d vertices", index,
                        instance.vertices_W.size(), num_vertices));
  }
  if (!mesh.uvs.empty() && mesh.uvs.size() != num_vertices) {
    return absl::InvalidArgumentError(absl::StrFormat("instance %d: %d uvs for %d vertices", index,
                                                      mesh.uvs.size(), num_vertices));
  }
  for (size_t i = 0; i < num_vertices; ++i) {
    if (!AllFinite(instance.vertices_W[i]) || !AllFinite(mesh.vertices[i])) {
      return absl::InvalidArgumentError(
          absl::StrFormat("instance %d: vertex %d is not finite", index, i));
    }
  }
  for (size_t i = 0; i < mesh.triangles.size(); ++i) {
    const Eigen::Vector3i& tri = mesh.triangles[i];
    for (int k = 0; k < 3; ++k) {
      if (tri[k] < 0 || static_cast<size_t>(tri[k]) >= num_vertices) {
        return absl::InvalidArgumentError(
            absl::StrFormat("instance %d: triangle %d has vertex index %d outside [0, %d)", index,
                            i, tri[k], num_vertices));
      }
    }
  }
  if (mesh.materials.empty()) {
    return absl::InvalidArgumentError(absl::StrFormat("instance %d: mesh has no material", index));
  }
  if (!mesh.triangle_materials.empty() && mesh.triangle_materials.size() != mesh.triangles.size()) {
    return absl::InvalidArgumentError(
        absl::StrFormat("instance %d: %d triangle_materials for %d triangles", index,
                        mesh.triangle_materials.size(), mesh.triangles.size()));
  }
  for (size_t i = 0; i < mesh.triangle_materials.size(); ++i) {
    const int m = mesh.triangle_materials[i];
    if (m < 0 || static_cast<size_t>(m) >= mesh.materials.size()) {
      return absl::InvalidArgumentError(
          absl::StrFormat("instance %d: triangle %d has material %d outside [0, %d)", index, i, m,
                          mesh.materials.size()));
    }
  }
  for (size_t i = 0; i < mesh.materials.size(); ++i) {
    const Material& material = mesh.materials[i];
    if (!material.diffuse_rgb.allFinite()) {
      return absl::InvalidArgumentError(
          absl::StrFormat("instance %d: material %d has a non-finite colour", index, i));
    }
    if (material.texture) {
      if (material.texture->empty() || material.texture->type() != CV_8UC3) {
        return absl::InvalidArgumentError(absl::StrFormat(
            "instance %d: material '%s' texture is %dx%d of type %d, expected non-empty CV_8UC3",
            index, material.name, material.texture->cols, material.texture->rows,
            material.texture->type()));
      }
      if (mesh.uvs.empty()) {
        return absl::InvalidArgumentError(
            absl::StrFormat("instance %d: material '%s' has a texture but the mesh has no uvs",
                            index, material.name));
      }
    }
  }
  return absl::OkStatus();
}

InstanceData MakeInstanceData(RenderInstance instance, bool mipmaps) {
  InstanceData data;
  data.instance_id = instance.instance_id;
  data.mesh = std::move(instance.mesh);
  data.vertices_W = std::move(instance.vertices_W);
  const TriangleMesh& mesh = *data.mesh;
  data.has_uvs = !mesh.uvs.empty();
  data.face_normals_W.resize(mesh.triangles.size());
  data.vertex_normals_W.assign(data.vertices_W.size(), Eigen::Vector3f::Zero());
  for (size_t i = 0; i < mesh.triangles.size(); ++i) {
    const Eigen::Vector3i& tri = mesh.triangles[i];
    const Eigen::Vector3f& a = data.vertices_W[tri[0]];
    const Eigen::Vector3f& b = data.vertices_W[tri[1]];
    const Eigen::Vector3f& c = data.vertices_W[tri[2]];
    // |cross| = twice the area: summing unnormalised cross products weights by area.
    const Eigen::Vector3f cross = (b - a).cross(c - a);
    for (int k = 0; k < 3; ++k) data.vertex_normals_W[tri[k]] += cross;
    const float norm = cross.norm();
    data.face_normals_W[i] = norm > 0.f ? Eigen::Vector3f(cross / norm) : Eigen::Vector3f::Zero();
  }
  for (auto& n : data.vertex_normals_W) {
    const float norm = n.norm();
    n = norm > 0.f ? Eigen::Vector3f(n / norm) : Eigen::Vector3f::Zero();
  }
  data.materials.reserve(mesh.materials.size());
  bool any_texture = false;
  for (const Material& material : mesh.materials) {
    MaterialData m{material.diffuse_rgb, material.texture, nullptr};
    if (material.texture && data.has_uvs) {
      m.mips = mipmaps ? CachedMipChain(material.texture)
                       : std::make_shared<const MipChain>(MipChain{*material.texture});
      any_texture = true;
    }
    data.materials.push_back(std::move(m));
  }
  if (any_texture) {
    // Texture footprint per triangle: sqrt(texel area / surface area) texels per metre.
    data.log2_texel_density.resize(mesh.triangles.size());
    for (size_t i = 0; i < mesh.triangles.size(); ++i) {
      const Eigen::Vector3i& tri = mesh.triangles[i];
      const int material_index = mesh.triangle_materials.empty() ? 0 : mesh.triangle_materials[i];
      const MaterialData& material = data.materials[material_index];
      float& density = data.log2_texel_density[i];
      density = -std::numeric_limits<float>::infinity();
      if (!material.mips) continue;
      const Eigen::Vector2f a = mesh.uvs[tri[0]], b = mesh.uvs[tri[1]], c = mesh.uvs[tri[2]];
      const Eigen::Vector2f ab = b - a, ac = c - a;
      const double uv_area = 0.5 * std::abs(double(ab.x()) * ac.y() - double(ab.y()) * ac.x());
      const double texel_area =
          uv_area * material.texture->cols * static_cast<double>(material.texture->rows);
      const double surface_area =
          0.5 * (data.vertices_W[tri[1]] - data.vertices_W[tri[0]])
                    .cast<double>()
                    .cross((data.vertices_W[tri[2]] - data.vertices_W[tri[0]]).cast<double>())
                    .norm();
      if (texel_area > 0 && surface_area > 0) {
        density = static_cast<float>(0.5 * std::log2(texel_area / surface_area));
      }
    }
  }
  return data;
}

// What one ray hit, resolved from Embree's ids and barycentrics.
struct SurfaceSample {
  Eigen::Vector3f p_W;
  Eigen::Vector3f normal_W;         // geometric, unit, facing the ray origin
  Eigen::Vector3f smooth_normal_W;  // interpolated vertex normal, same side as normal_W
  Eigen::Vector3f p_O_rest;
};

// Embree's barycentrics: p = (1 - u - v) * v0 + u * v1 + v * v2.
SurfaceSample Resolve(const InstanceData& data, unsigned prim_id, float u, float v,
                      const Eigen::Vector3f& direction_W) {
  const Eigen::Vector3i& tri = data.mesh->triangles[prim_id];
  const float w = 1.f - u - v;
  SurfaceSample s;
  s.p_W = w * data.vertices_W[tri[0]] + u * data.vertices_W[tri[1]] + v * data.vertices_W[tri[2]];
  const std::vector<Eigen::Vector3f>& rest = data.mesh->vertices;
  s.p_O_rest = w * rest[tri[0]] + u * rest[tri[1]] + v * rest[tri[2]];
  Eigen::Vector3f n = data.face_normals_W[prim_id];
  const bool back_facing = n.dot(direction_W) > 0.f;
  if (back_facing) n = -n;
  s.normal_W = n;
  Eigen::Vector3f ns = w * data.vertex_normals_W[tri[0]] + u * data.vertex_normals_W[tri[1]] +
                       v * data.vertex_normals_W[tri[2]];
  const float ns_norm = ns.norm();
  if (ns_norm > 1e-6f) {
    ns /= ns_norm;
    if (back_facing) ns = -ns;
  } else {
    ns = n;
  }
  s.smooth_normal_W = ns;
  return s;
}

// Mip-mapped lookup at level of detail `lod` (log2 of level-0 texels per pixel); lod <= 0 is a
// plain bilinear lookup of the texture.
Eigen::Vector3f SampleMipmapped(const MipChain& mips, TextureFilter filter, float s, float t,
                                float lod) {
  if (!(lod > 0.f) || mips.size() == 1) return SampleTexture(mips[0], s, t);
  const int last = static_cast<int>(mips.size()) - 1;
  if (lod >= last) return SampleTexture(mips[last], s, t);
  if (filter == TextureFilter::kNearestMipmap) {
    return SampleTexture(mips[static_cast<int>(lod + 0.5f)], s, t);
  }
  const int level = static_cast<int>(lod);
  const float fraction = lod - level;
  const Eigen::Vector3f fine = SampleTexture(mips[level], s, t);
  if (fraction < 1e-3f) return fine;
  return (1.f - fraction) * fine + fraction * SampleTexture(mips[level + 1], s, t);
}

// `log2_pixel_footprint_m`: log2 of the pixel's footprint on the surface, metres.
Eigen::Vector3f Albedo(const InstanceData& data, TextureFilter filter, unsigned prim_id, float u,
                       float v, float log2_pixel_footprint_m) {
  const TriangleMesh& mesh = *data.mesh;
  const int material_index = mesh.triangle_materials.empty() ? 0 : mesh.triangle_materials[prim_id];
  const MaterialData& material = data.materials[material_index];
  if (!material.mips) return material.diffuse_rgb;
  const Eigen::Vector3i& tri = mesh.triangles[prim_id];
  const float w = 1.f - u - v;
  const Eigen::Vector2f st = w * mesh.uvs[tri[0]] + u * mesh.uvs[tri[1]] + v * mesh.uvs[tri[2]];
  const float lod = data.log2_texel_density[prim_id] + log2_pixel_footprint_m;
  return material.diffuse_rgb.cwiseProduct(
      SampleMipmapped(*material.mips, filter, st.x(), st.y(), lod));
}

}  // namespace

struct Renderer::Impl {
  RTCDevice device = nullptr;
  RTCScene scene = nullptr;
  std::vector<InstanceData> instances;  // index = Embree geometry id
  int num_threads = 1;
  TextureFilter texture_filter = TextureFilter::kTrilinear;
  int64_t num_triangles = 0;

  ~Impl() {
    if (scene) rtcReleaseScene(scene);
  }

  // Per-render constants.
  struct Frame {
    const geometry::PinholeCamera* camera;
    Eigen::Matrix3f R_WC;
    Eigen::Matrix3f R_CW;
    Eigen::Vector3f p_WC;
    bool distorted;
    Eigen::Vector3f light_W;  // unit direction to the light
    Eigen::Vector3f light_colour;
    float ambient, intensity;
    float inverse_focal_px;  // 1 / sqrt(fx fy)
    bool shadows;
    Eigen::Vector3f background;
    RenderOutput* output;
  };

  void RenderPacket(const Frame& frame, int x0, int y0, RTCIntersectContext* context) const;
  void RenderTiles(const Frame& frame, std::atomic<int>* next_tile, int tiles_x,
                   int num_tiles) const;
};

void Renderer::Impl::RenderPacket(const Frame& frame, int x0, int y0,
                                  RTCIntersectContext* context) const {
  constexpr int kLanes = kPacketSide * kPacketSide;
  const int width = frame.camera->width(), height = frame.camera->height();
  const float fx = static_cast<float>(frame.camera->fx());
  const float fy = static_cast<float>(frame.camera->fy());
  const float cx = static_cast<float>(frame.camera->cx());
  const float cy = static_cast<float>(frame.camera->cy());
  RTCRayHit16 packet;
  alignas(64) int valid[kLanes];
  for (int lane = 0; lane < kLanes; ++lane) {
    const int x = x0 + lane % kPacketSide, y = y0 + lane / kPacketSide;
    valid[lane] = (x < width && y < height) ? -1 : 0;
    // Ray direction with z_C = 1, so the hit distance t is the depth (z in C) directly.
    Eigen::Vector3f dir_C;
    if (frame.distorted) {
      dir_C = frame.camera->Ray(Eigen::Vector2d(x, y)).cast<float>();
    } else {
      dir_C = Eigen::Vector3f((x - cx) / fx, (y - cy) / fy, 1.f);
    }
    const Eigen::Vector3f dir_W = frame.R_WC * dir_C;
    packet.ray.org_x[lane] = frame.p_WC.x();
    packet.ray.org_y[lane] = frame.p_WC.y();
    packet.ray.org_z[lane] = frame.p_WC.z();
    packet.ray.dir_x[lane] = dir_W.x();
    packet.ray.dir_y[lane] = dir_W.y();
    packet.ray.dir_z[lane] = dir_W.z();
    packet.ray.tnear[lane] = 0.f;
    packet.ray.tfar[lane] = std::numeric_limits<float>::infinity();
    packet.ray.time[lane] = 0.f;
    packet.ray.mask[lane] = 0xFFFFFFFFu;
    packet.ray.id[lane] = lane;
    packet.ray.flags[lane] = 0;
    packet.hit.geomID[lane] = RTC_INVALID_GEOMETRY_ID;
    packet.hit.primID[lane] = RTC_INVALID_GEOMETRY_ID;
    packet.hit.instID[0][lane] = RTC_INVALID_GEOMETRY_ID;
  }
  rtcIntersect16(valid, scene, context, &packet);

  RenderOutput& out = *frame.output;
  const float nan = std::numeric_limits<float>::quiet_NaN();
  // Shading inputs kept for the shadow pass.
  Eigen::Vector3f albedo[kLanes];
  float n_dot_l[kLanes];
  RTCRay16 shadow;
  alignas(64) int shadow_valid[kLanes];
  bool any_shadow_ray = false;

  for (int lane = 0; lane < kLanes; ++lane) {
    shadow_valid[lane] = 0;
    n_dot_l[lane] = 0.f;
    if (!valid[lane]) continue;
    const int x = x0 + lane % kPacketSide, y = y0 + lane / kPacketSide;
    const unsigned geom_id = packet.hit.geomID[lane];
    if (geom_id == RTC_INVALID_GEOMETRY_ID) {
      out.depth_m.at<float>(y, x) = 0.f;
      out.instance.at<uint16_t>(y, x) = 0;
      out.surface_O.at<cv::Vec3f>(y, x) = cv::Vec3f(nan, nan, nan);
      out.normal_C.at<cv::Vec3f>(y, x) = cv::Vec3f(0.f, 0.f, 0.f);
      albedo[lane] = Eigen::Vector3f::Constant(-1.f);  // marks background
      continue;
    }
    const InstanceData& data = instances[geom_id];
    const unsigned prim_id = packet.hit.primID[lane];
    const float u = packet.hit.u[lane], v = packet.hit.v[lane];
    const Eigen::Vector3f dir_W(packet.ray.dir_x[lane], packet.ray.dir_y[lane],
                                packet.ray.dir_z[lane]);
    const SurfaceSample s = Resolve(data, prim_id, u, v, dir_W);
    out.depth_m.at<float>(y, x) = packet.ray.tfar[lane];
    out.instance.at<uint16_t>(y, x) = static_cast<uint16_t>(data.instance_id);
    if (data.instance_id > 0) {
      out.surface_O.at<cv::Vec3f>(y, x) = cv::Vec3f(s.p_O_rest.x(), s.p_O_rest.y(), s.p_O_rest.z());
    } else {
      out.surface_O.at<cv::Vec3f>(y, x) = cv::Vec3f(nan, nan, nan);
    }
    const Eigen::Vector3f n_C = frame.R_CW * s.normal_W;
    out.normal_C.at<cv::Vec3f>(y, x) = cv::Vec3f(n_C.x(), n_C.y(), n_C.z());
    // Pixel footprint on the surface: ray length / f across the ray, stretched by 1 / cos theta
    // along the slope; the geometric mean of the two keeps a balance of blur and aliasing.
    float log2_footprint_m = 0.f;
    if (!data.log2_texel_density.empty()) {
      const float ray_length = packet.ray.tfar[lane] * dir_W.norm();
      const float cos_theta = std::max(1e-3f, std::abs(s.normal_W.dot(dir_W)) / dir_W.norm());
      log2_footprint_m = std::log2(ray_length * frame.inverse_focal_px / std::sqrt(cos_theta));
    }
    albedo[lane] = Albedo(data, texture_filter, prim_id, u, v, log2_footprint_m);
    // A surface whose geometric normal faces away from the light is in its own shadow.
    const float geometric_n_dot_l = s.normal_W.dot(frame.light_W);
    n_dot_l[lane] =
        geometric_n_dot_l > 0.f ? std::max(0.f, s.smooth_normal_W.dot(frame.light_W)) : 0.f;
    if (frame.shadows && n_dot_l[lane] > 0.f) {
      const Eigen::Vector3f origin = s.p_W + kShadowOffset_m * s.normal_W;
      shadow.org_x[lane] = origin.x();
      shadow.org_y[lane] = origin.y();
      shadow.org_z[lane] = origin.z();
      shadow.dir_x[lane] = frame.light_W.x();
      shadow.dir_y[lane] = frame.light_W.y();
      shadow.dir_z[lane] = frame.light_W.z();
      shadow.tnear[lane] = 0.f;
      shadow.tfar[lane] = std::numeric_limits<float>::infinity();
      shadow.time[lane] = 0.f;
      shadow.mask[lane] = 0xFFFFFFFFu;
      shadow.id[lane] = lane;
      shadow.flags[lane] = 0;
      shadow_valid[lane] = -1;
      any_shadow_ray = true;
    }
  }
  if (any_shadow_ray) rtcOccluded16(shadow_valid, scene, context, &shadow);

  for (int lane = 0; lane < kLanes; ++lane) {
    if (!valid[lane]) continue;
    const int x = x0 + lane % kPacketSide, y = y0 + lane / kPacketSide;
    Eigen::Vector3f linear;
    if (albedo[lane].x() < 0.f) {
      linear = frame.background;
    } else {
      float direct = n_dot_l[lane];
      // Embree sets tfar to -inf for occluded shadow rays.
      if (shadow_valid[lane] && shadow.tfar[lane] < 0.f) direct = 0.f;
      linear = albedo[lane].cwiseProduct(frame.light_colour) *
               (frame.ambient + frame.intensity * direct);
    }
    cv::Vec3b& pixel = out.rgb.at<cv::Vec3b>(y, x);
    pixel[0] = EncodeSrgb(linear.x());
    pixel[1] = EncodeSrgb(linear.y());
    pixel[2] = EncodeSrgb(linear.z());
  }
}

void Renderer::Impl::RenderTiles(const Frame& frame, std::atomic<int>* next_tile, int tiles_x,
                                 int num_tiles) const {
  RTCIntersectContext context;
  rtcInitIntersectContext(&context);
  context.flags = RTC_INTERSECT_CONTEXT_FLAG_COHERENT;
  for (int tile = next_tile->fetch_add(1); tile < num_tiles; tile = next_tile->fetch_add(1)) {
    const int tx = (tile % tiles_x) * kTileSide, ty = (tile / tiles_x) * kTileSide;
    for (int y = ty; y < ty + kTileSide; y += kPacketSide) {
      if (y >= frame.camera->height()) break;
      for (int x = tx; x < tx + kTileSide; x += kPacketSide) {
        if (x >= frame.camera->width()) break;
        RenderPacket(frame, x, y, &context);
      }
    }
  }
}

Renderer::Renderer(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
Renderer::~Renderer() = default;

absl::StatusOr<std::unique_ptr<Renderer>> Renderer::Create(std::vector<RenderInstance> instances) {
  return Create(std::move(instances), Options());
}

absl::StatusOr<std::unique_ptr<Renderer>> Renderer::Create(std::vector<RenderInstance> instances,
                                                           const Options& options) {
  if (instances.empty()) return absl::InvalidArgumentError("no instances to render");
  if (options.num_threads < 0) {
    return absl::InvalidArgumentError(
        absl::StrFormat("num_threads %d is negative", options.num_threads));
  }
  std::set<int> object_ids;
  for (size_t i = 0; i < instances.size(); ++i) {
    DON_RETURN_IF_ERROR(ValidateInstance(instances[i], i));
    const int id = instances[i].instance_id;
    if (id > 0 && !object_ids.insert(id).second) {
      return absl::InvalidArgumentError(
          absl::StrFormat("instance %d: instance_id %d is used twice", i, id));
    }
  }

  auto impl = std::make_unique<Impl>();
  impl->device = SharedDevice();
  if (!impl->device) {
    return absl::InternalError(absl::StrFormat("cannot create the Embree device: %s",
                                               EmbreeErrorString(rtcGetDeviceError(nullptr))));
  }
  impl->num_threads = options.num_threads > 0
                          ? options.num_threads
                          : std::max(1, static_cast<int>(std::thread::hardware_concurrency()));
  impl->texture_filter = options.texture_filter;
  impl->scene = rtcNewScene(impl->device);
  rtcSetSceneBuildQuality(impl->scene, RTC_BUILD_QUALITY_HIGH);
  impl->instances.reserve(instances.size());
  for (RenderInstance& instance : instances) {
    InstanceData data =
        MakeInstanceData(std::move(instance), options.texture_filter != TextureFilter::kBilinear);
    const TriangleMesh& mesh = *data.mesh;
    RTCGeometry geometry = rtcNewGeometry(impl->device, RTC_GEOMETRY_TYPE_TRIANGLE);
    // rtcSetNewGeometryBuffer pads the buffer as Embree's SIMD loads need.
    auto* vertices = static_cast<float*>(
        rtcSetNewGeometryBuffer(geometry, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3,
                                3 * sizeof(float), data.vertices_W.size()));
    auto* indices = static_cast<unsigned*>(
        rtcSetNewGeometryBuffer(geometry, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3,
                                3 * sizeof(unsigned), mesh.triangles.size()));
    if (!vertices || !indices) {
      rtcReleaseGeometry(geometry);
      return absl::ResourceExhaustedError(
          absl::StrFormat("Embree could not allocate buffers: %s",
                          EmbreeErrorString(rtcGetDeviceError(impl->device))));
    }
    for (size_t i = 0; i < data.vertices_W.size(); ++i) {
      vertices[3 * i + 0] = data.vertices_W[i].x();
      vertices[3 * i + 1] = data.vertices_W[i].y();
      vertices[3 * i + 2] = data.vertices_W[i].z();
    }
    for (size_t i = 0; i < mesh.triangles.size(); ++i) {
      for (int k = 0; k < 3; ++k) indices[3 * i + k] = static_cast<unsigned>(mesh.triangles[i][k]);
    }
    rtcCommitGeometry(geometry);
    const unsigned geom_id = rtcAttachGeometry(impl->scene, geometry);
    rtcReleaseGeometry(geometry);
    DON_CHECK(geom_id == impl->instances.size());
    impl->num_triangles += static_cast<int64_t>(mesh.triangles.size());
    impl->instances.push_back(std::move(data));
  }
  rtcCommitScene(impl->scene);
  const RTCError error = rtcGetDeviceError(impl->device);
  if (error != RTC_ERROR_NONE) {
    return absl::InternalError(
        absl::StrFormat("Embree scene build failed: %s", EmbreeErrorString(error)));
  }
  return std::unique_ptr<Renderer>(new Renderer(std::move(impl)));
}

absl::StatusOr<RenderOutput> Renderer::Render(const geometry::PinholeCamera& camera,
                                              const geometry::RigidTransform& X_WC,
                                              const Lighting& lighting) const {
  RenderOutput output;
  DON_RETURN_IF_ERROR(RenderInto(camera, X_WC, lighting, &output));
  return output;
}

absl::Status Renderer::RenderInto(const geometry::PinholeCamera& camera,
                                  const geometry::RigidTransform& X_WC, const Lighting& lighting,
                                  RenderOutput* output) const {
  DON_CHECK(output != nullptr);
  if (!X_WC.matrix().allFinite()) {
    return absl::InvalidArgumentError("camera pose X_WC is not finite");
  }
  const double light_norm = lighting.direction_to_light_W.norm();
  if (!(light_norm > 0) || !std::isfinite(light_norm)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "light direction (%g, %g, %g) is zero or not finite", lighting.direction_to_light_W.x(),
        lighting.direction_to_light_W.y(), lighting.direction_to_light_W.z()));
  }
  if (!(lighting.intensity >= 0) || !(lighting.ambient >= 0) || !lighting.colour.allFinite() ||
      !std::isfinite(lighting.intensity) || !std::isfinite(lighting.ambient) ||
      !lighting.background_rgb.allFinite()) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "lighting intensity %g and ambient %g must be finite and >= 0, colours finite",
        lighting.intensity, lighting.ambient));
  }
  const int width = camera.width(), height = camera.height();
  output->rgb.create(height, width, CV_8UC3);
  output->depth_m.create(height, width, CV_32FC1);
  output->instance.create(height, width, CV_16UC1);
  output->surface_O.create(height, width, CV_32FC3);
  output->normal_C.create(height, width, CV_32FC3);

  Impl::Frame frame;
  frame.camera = &camera;
  frame.R_WC = X_WC.linear().cast<float>();
  frame.R_CW = frame.R_WC.transpose();
  frame.p_WC = X_WC.translation().cast<float>();
  frame.distorted = !camera.distortion().IsZero();
  frame.light_W = (lighting.direction_to_light_W / light_norm).cast<float>();
  frame.light_colour = lighting.colour.cast<float>();
  frame.ambient = static_cast<float>(lighting.ambient);
  frame.intensity = static_cast<float>(lighting.intensity);
  frame.shadows = lighting.shadows;
  frame.inverse_focal_px = static_cast<float>(1.0 / std::sqrt(camera.fx() * camera.fy()));
  frame.background = lighting.background_rgb.cast<float>();
  frame.output = output;

  const int tiles_x = (width + kTileSide - 1) / kTileSide;
  const int tiles_y = (height + kTileSide - 1) / kTileSide;
  const int num_tiles = tiles_x * tiles_y;
  std::atomic<int> next_tile{0};
  const int num_threads = std::min(impl_->num_threads, num_tiles);
  std::vector<std::thread> workers;
  workers.reserve(num_threads > 0 ? num_threads - 1 : 0);
  for (int i = 1; i < num_threads; ++i) {
    workers.emplace_back([&] { impl_->RenderTiles(frame, &next_tile, tiles_x, num_tiles); });
  }
  impl_->RenderTiles(frame, &next_tile, tiles_x, num_tiles);
  for (std::thread& worker : workers) worker.join();
  return absl::OkStatus();
}

Renderer::Hit Renderer::CastRay(const Eigen::Vector3d& origin_W,
                                const Eigen::Vector3d& direction_W) const {
  Hit result;
  const double norm = direction_W.norm();
  if (!(norm > 0) || !std::isfinite(norm) || !origin_W.allFinite()) return result;
  const Eigen::Vector3d unit_W = direction_W / norm;
  RTCIntersectContext context;
  rtcInitIntersectContext(&context);
  RTCRayHit ray_hit;
  ray_hit.ray.org_x = static_cast<float>(origin_W.x());
  ray_hit.ray.org_y = static_cast<float>(origin_W.y());
  ray_hit.ray.org_z = static_cast<float>(origin_W.z());
  ray_hit.ray.dir_x = static_cast<float>(unit_W.x());
  ray_hit.ray.dir_y = static_cast<float>(unit_W.y());
  ray_hit.ray.dir_z = static_cast<float>(unit_W.z());
  ray_hit.ray.tnear = 0.f;
  ray_hit.ray.tfar = std::numeric_limits<float>::infinity();
  ray_hit.ray.time = 0.f;
  ray_hit.ray.mask = 0xFFFFFFFFu;
  ray_hit.ray.id = 0;
  ray_hit.ray.flags = 0;
  ray_hit.hit.geomID = RTC_INVALID_GEOMETRY_ID;
  ray_hit.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
  rtcIntersect1(impl_->scene, &context, &ray_hit);
  if (ray_hit.hit.geomID == RTC_INVALID_GEOMETRY_ID) return result;
  const InstanceData& data = impl_->instances[ray_hit.hit.geomID];
  const SurfaceSample s =
      Resolve(data, ray_hit.hit.primID, ray_hit.hit.u, ray_hit.hit.v, unit_W.cast<float>());
  result.hit = true;
  result.distance_m = ray_hit.ray.tfar;
  result.instance_id = data.instance_id;
  result.p_W = s.p_W.cast<double>();
  result.normal_W = s.normal_W.cast<double>();
  result.p_O_rest = s.p_O_rest.cast<double>();
  return result;
}

int Renderer::num_instances() const { return static_cast<int>(impl_->instances.size()); }
int64_t Renderer::num_triangles() const { return impl_->num_triangles; }

}  // namespace don::sim
