#include "core/fusion/mesh_depth_renderer.h"

#include <embree3/rtcore.h>

#include <algorithm>
#include <atomic>
#include <cstring>
#include <limits>
#include <thread>

#include "absl/strings/str_format.h"

namespace don::fusion {
namespace {

constexpr int kPacketSide = 4;  // 4x4 coherent primary rays per rtcIntersect16
constexpr int kTileSide = 32;   // threads take 32x32 pixel tiles from a shared counter

}  // namespace

struct MeshDepthRenderer::Impl {
  Options options;
  RTCDevice device = nullptr;
  RTCScene scene = nullptr;
  int64_t num_triangles = 0;
  ~Impl() {
    if (scene) rtcReleaseScene(scene);
    if (device) rtcReleaseDevice(device);
  }
};

MeshDepthRenderer::MeshDepthRenderer(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
MeshDepthRenderer::~MeshDepthRenderer() = default;
int64_t MeshDepthRenderer::num_triangles() const { return impl_->num_triangles; }

absl::StatusOr<std::unique_ptr<MeshDepthRenderer>> MeshDepthRenderer::Create(
    const std::vector<Eigen::Vector3f>& vertices_W, const std::vector<Eigen::Vector3i>& triangles,
    const Options& options) {
  if (triangles.empty()) {
    return absl::InvalidArgumentError("cannot render depth from a mesh with no triangles");
  }
  const int num_vertices = static_cast<int>(vertices_W.size());
  for (size_t i = 0; i < vertices_W.size(); ++i) {
    if (!vertices_W[i].allFinite()) {
      return absl::InvalidArgumentError(absl::StrFormat("mesh vertex %d is not finite", i));
    }
  }
  for (size_t i = 0; i < triangles.size(); ++i) {
    const Eigen::Vector3i& t = triangles[i];
    if (t.minCoeff() < 0 || t.maxCoeff() >= num_vertices) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "mesh triangle %d has vertex indices (%d, %d, %d) outside [0, %d)", i, t[0], t[1], t[2],
          num_vertices));
    }
  }
  auto impl = std::make_unique<Impl>();
  impl->options = options;
  impl->options.num_threads = std::max(1, options.num_threads);
  impl->device = rtcNewDevice(absl::StrFormat("threads=%d", impl->options.num_threads).c_str());
  if (!impl->device) {
    return absl::InternalError("cannot create the Embree device");
  }
  impl->scene = rtcNewScene(impl->device);
  RTCGeometry geometry = rtcNewGeometry(impl->device, RTC_GEOMETRY_TYPE_TRIANGLE);
  auto* vertex_buffer = static_cast<float*>(rtcSetNewGeometryBuffer(
      geometry, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, 3 * sizeof(float), vertices_W.size()));
  auto* index_buffer = static_cast<unsigned*>(rtcSetNewGeometryBuffer(
      geometry, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3, 3 * sizeof(unsigned), triangles.size()));
  if (!vertex_buffer || !index_buffer) {
    rtcReleaseGeometry(geometry);
    return absl::ResourceExhaustedError(absl::StrFormat(
        "Embree could not allocate buffers for %d vertices, %d triangles", vertices_W.size(),
        triangles.size()));
  }
  for (size_t i = 0; i < vertices_W.size(); ++i) {
    std::memcpy(vertex_buffer + 3 * i, vertices_W[i].data(), 3 * sizeof(float));
  }
  for (size_t i = 0; i < triangles.size(); ++i) {
    for (int k = 0; k < 3; ++k) index_buffer[3 * i + k] = static_cast<unsigned>(triangles[i][k]);
  }
  rtcCommitGeometry(geometry);
  rtcAttachGeometry(impl->scene, geometry);
  rtcReleaseGeometry(geometry);
  rtcCommitScene(impl->scene);
  const RTCError error = rtcGetDeviceError(impl->device);
  if (error != RTC_ERROR_NONE) {
    return absl::InternalError(absl::StrFormat("Embree scene build failed (error %d)", error));
  }
  impl->num_triangles = static_cast<int64_t>(triangles.size());
  return std::unique_ptr<MeshDepthRenderer>(new MeshDepthRenderer(std::move(impl)));
}

absl::Status MeshDepthRenderer::Render(const geometry::PinholeCamera& camera,
                                       const geometry::RigidTransform& X_WC, cv::Mat* depth_m,
                                       cv::Mat* triangle_id) const {
  if (!depth_m) return absl::InvalidArgumentError("Render needs a depth output");
  if (!X_WC.matrix().allFinite()) return absl::InvalidArgumentError("X_WC is not finite");
  const int width = camera.width(), height = camera.height();
  depth_m->create(height, width, CV_32FC1);
  if (triangle_id) triangle_id->create(height, width, CV_32SC1);
  const Eigen::Matrix3f R_WC = X_WC.linear().cast<float>();
  const Eigen::Vector3f p_WC = X_WC.translation().cast<float>();
  const bool distorted = !camera.distortion().IsZero();
  const float fx = camera.fx(), fy = camera.fy(), cx = camera.cx(), cy = camera.cy();
  const int tiles_x = (width + kTileSide - 1) / kTileSide;
  const int tiles_y = (height + kTileSide - 1) / kTileSide;
  std::atomic<int> next_tile{0};
  RTCScene scene = impl_->scene;

  auto worker = [&] {
    RTCIntersectContext context;
    rtcInitIntersectContext(&context);
    context.flags = RTC_INTERSECT_CONTEXT_FLAG_COHERENT;
    constexpr int kLanes = kPacketSide * kPacketSide;
    RTCRayHit16 packet;
    alignas(64) int valid[kLanes];
    for (int tile = next_tile++; tile < tiles_x * tiles_y; tile = next_tile++) {
      const int tx0 = (tile % tiles_x) * kTileSide, ty0 = (tile / tiles_x) * kTileSide;
      for (int y0 = ty0; y0 < std::min(ty0 + kTileSide, height); y0 += kPacketSide) {
        for (int x0 = tx0; x0 < std::min(tx0 + kTileSide, width); x0 += kPacketSide) {
          for (int lane = 0; lane < kLanes; ++lane) {
            const int x = x0 + lane % kPacketSide, y = y0 + lane / kPacketSide;
            valid[lane] = (x < width && y < height) ? -1 : 0;
            const Eigen::Vector3f dir_C =
                distorted ? camera.Ray(Eigen::Vector2d(x, y)).cast<float>()
                          : Eigen::Vector3f((x - cx) / fx, (y - cy) / fy, 1.f);
            const Eigen::Vector3f dir_W = R_WC * dir_C;
            packet.ray.org_x[lane] = p_WC.x();
            packet.ray.org_y[lane] = p_WC.y();
            packet.ray.org_z[lane] = p_WC.z();
            packet.ray.dir_x[lane] = dir_W.x();
            packet.ray.dir_y[lane] = dir_W.y();
            packet.ray.dir_z[lane] = dir_W.z();
            packet.ray.tnear[lane] = 0.f;
            packet.ray.tfar[lane] = std::numeric_limits<float>::infinity();
            packet.ray.time[lane] = 0.f;
            packet.ray.mask[lane] = 0xFFFFFFFFu;  // Debian's Embree is built with ray masks
            packet.ray.id[lane] = lane;
            packet.ray.flags[lane] = 0;
            packet.hit.geomID[lane] = RTC_INVALID_GEOMETRY_ID;
            packet.hit.primID[lane] = RTC_INVALID_GEOMETRY_ID;
            packet.hit.instID[0][lane] = RTC_INVALID_GEOMETRY_ID;
          }
          rtcIntersect16(valid, scene, &context, &packet);
          for (int lane = 0; lane < kLanes; ++lane) {
            if (!valid[lane]) continue;
            const int x = x0 + lane % kPacketSide, y = y0 + lane / kPacketSide;
            const bool hit = packet.hit.geomID[lane] != RTC_INVALID_GEOMETRY_ID;
            depth_m->at<float>(y, x) = hit ? packet.ray.tfar[lane] : 0.f;
            if (triangle_id) {
              triangle_id->at<int32_t>(y, x) = hit ? static_cast<int32_t>(packet.hit.primID[lane])
                                                   : -1;
            }
          }
        }
      }
    }
  };
  const int threads = impl_->options.num_threads;
  std::vector<std::thread> pool;
  for (int i = 1; i < threads; ++i) pool.emplace_back(worker);
  worker();
  for (auto& t : pool) t.join();
  return absl::OkStatus();
}

}  // namespace don::fusion
