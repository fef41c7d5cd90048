#include "core/fusion/tsdf_fusion.h"

#include <dlfcn.h>

#include <algorithm>
#include <chrono>
#include <cstring>
#include <cmath>
#include <exception>
#include <thread>
#include <unordered_map>
#include <unordered_set>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/common/status_macros.h"
#include "open3d/camera/PinholeCameraIntrinsic.h"
#include "open3d/geometry/Image.h"
#include "open3d/geometry/RGBDImage.h"
#include "open3d/geometry/TriangleMesh.h"
#include "open3d/pipelines/integration/ScalableTSDFVolume.h"
#include "open3d/utility/Logging.h"
#include "opencv2/calib3d.hpp"
#include "opencv2/imgproc.hpp"

namespace don::fusion {
namespace {

namespace o3d = open3d;

double SecondsSince(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

// Remaps a distorted depth image onto the undistorted pinhole camera with the same K (nearest
// neighbour: depth must not be blended across edges).
cv::Mat UndistortDepth(const cv::Mat& depth_mm, const geometry::PinholeCamera& camera) {
  cv::Mat K(3, 3, CV_64F);
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) K.at<double>(r, c) = camera.K()(r, c);
  const auto d = camera.distortion().AsArray();
  const cv::Mat dist(1, 5, CV_64F, const_cast<double*>(d.data()));
  cv::Mat map1, map2, out;
  cv::initUndistortRectifyMap(K, dist, cv::Mat(), K, depth_mm.size(), CV_32FC1, map1, map2);
  cv::remap(depth_mm, out, map1, map2, cv::INTER_NEAREST, cv::BORDER_CONSTANT, 0);
  return out;
}

struct CellHash {
  size_t operator()(const Eigen::Vector3i& c) const {
    return (static_cast<size_t>(c.x()) * 73856093u) ^ (static_cast<size_t>(c.y()) * 19349663u) ^
           (static_cast<size_t>(c.z()) * 83492791u);
  }
};

// Open3D's OpenMP thread count, set without linking libgomp directly (it comes with Open3D).
void SetOpenMpThreads(int threads) {
  using SetNumThreads = void (*)(int);
  if (auto set = reinterpret_cast<SetNumThreads>(dlsym(RTLD_DEFAULT, "omp_set_num_threads"))) {
    set(threads);
  }
}

}  // namespace

struct TsdfVolume::Impl {
  FusionOptions options;
  std::unique_ptr<o3d::pipelines::integration::ScalableTSDFVolume> volume;
  o3d::geometry::RGBDImage rgbd;  // reused buffers (fresh memory is slow here)
  cv::Mat local_max, local_min, invalid_as_far;  // depth-discontinuity filter buffers
};

TsdfVolume::TsdfVolume(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
TsdfVolume::~TsdfVolume() = default;

absl::StatusOr<std::unique_ptr<TsdfVolume>> TsdfVolume::Create(const FusionOptions& options) {
  if (!(options.voxel_size_m > 0) || !(options.truncation_voxels > 0) ||
      !(options.max_depth_m > 0)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "fusion needs a positive voxel size (%g m), truncation (%g voxels) and depth limit (%g m)",
        options.voxel_size_m, options.truncation_voxels, options.max_depth_m));
  }
  o3d::utility::SetVerbosityLevel(o3d::utility::VerbosityLevel::Error);
  auto impl = std::make_unique<Impl>();
  impl->options = options;
  try {
    impl->volume = std::make_unique<o3d::pipelines::integration::ScalableTSDFVolume>(
        options.voxel_size_m, options.voxel_size_m * options.truncation_voxels,
        options.integrate_colour ? o3d::pipelines::integration::TSDFVolumeColorType::RGB8
                                 : o3d::pipelines::integration::TSDFVolumeColorType::NoColor);
  } catch (const std::exception& e) {
    return absl::InternalError(absl::StrCat("Open3D could not create the TSDF volume: ", e.what()));
  }
  return std::unique_ptr<TsdfVolume>(new TsdfVolume(std::move(impl)));
}

absl::StatusOr<int> TsdfVolume::Integrate(const cv::Mat& depth_mm_in, const cv::Mat& rgb,
                                          const geometry::PinholeCamera& camera,
                                          const geometry::RigidTransform& X_WC) {
  const FusionOptions& options = impl_->options;
  const int width = camera.width(), height = camera.height();
  if (depth_mm_in.type() != CV_16UC1 || depth_mm_in.cols != width || depth_mm_in.rows != height) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "depth must be CV_16UC1 %dx%d, got type %d %dx%d", width, height, depth_mm_in.type(),
        depth_mm_in.cols, depth_mm_in.rows));
  }
  if (options.integrate_colour &&
      (rgb.type() != CV_8UC3 || rgb.cols != width || rgb.rows != height)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("colour integration needs a CV_8UC3 %dx%d RGB image", width, height));
  }
  if (!X_WC.matrix().allFinite()) {
    return absl::InvalidArgumentError("camera pose X_WC is not finite");
  }
  const cv::Mat depth_mm =
      camera.distortion().IsZero() ? depth_mm_in : UndistortDepth(depth_mm_in, camera);
  // Depth-discontinuity filter: the range of valid depths around each pixel.
  const bool edge_filter = options.depth_edge_relative > 0 && options.depth_edge_radius_px > 0;
  cv::Mat& local_max = impl_->local_max;
  cv::Mat& local_min = impl_->local_min;
  if (edge_filter) {
    const int side = 2 * options.depth_edge_radius_px + 1;
    const cv::Mat kernel = cv::getStructuringElement(cv::MORPH_RECT, cv::Size(side, side));
    cv::dilate(depth_mm, local_max, kernel);  // invalid pixels are 0: never the maximum
    impl_->invalid_as_far.create(depth_mm.size(), CV_16UC1);
    impl_->invalid_as_far.setTo(cv::Scalar(65535));
    depth_mm.copyTo(impl_->invalid_as_far, depth_mm > 0);
    cv::erode(impl_->invalid_as_far, local_min, kernel);  // ... and never the minimum
  }
  const float edge_relative = static_cast<float>(options.depth_edge_relative);

  o3d::geometry::Image& depth = impl_->rgbd.depth_;
  if (depth.width_ != width || depth.height_ != height) depth.Prepare(width, height, 1, 4);
  const bool crop = options.Crops();
  const Eigen::Matrix3d R_WC = X_WC.linear();
  const Eigen::Vector3d p_WC = X_WC.translation();
  const double fx = camera.fx(), fy = camera.fy(), cx = camera.cx(), cy = camera.cy();
  const double max_depth_mm = options.max_depth_m * 1000.0;
  int integrated = 0;
  for (int v = 0; v < height; ++v) {
    const uint16_t* in = depth_mm.ptr<uint16_t>(v);
    const uint16_t* row_max = edge_filter ? local_max.ptr<uint16_t>(v) : nullptr;
    const uint16_t* row_min = edge_filter ? local_min.ptr<uint16_t>(v) : nullptr;
    float* out = depth.PointerAt<float>(0, v);
    const double y = (v - cy) / fy;
    // p_W(z) = p_WC + z * (R_WC * ray): linear in z, so precompute the row's pieces.
    for (int u = 0; u < width; ++u) {
      const uint16_t z_mm = in[u];
      float z_m = 0.f;
      if (z_mm > 0 && z_mm <= max_depth_mm &&
          !(edge_filter && row_max[u] - row_min[u] > edge_relative * z_mm)) {
        z_m = z_mm * 1e-3f;
        if (crop) {
          const Eigen::Vector3d ray_C((u - cx) / fx, y, 1.0);
          if (!options.Keeps(p_WC + R_WC * (ray_C * z_m))) z_m = 0.f;
        }
      }
      out[u] = z_m;
      integrated += z_m > 0.f;
    }
  }
  if (integrated == 0) return 0;
  if (options.integrate_colour) {
    o3d::geometry::Image& colour = impl_->rgbd.color_;
    if (colour.width_ != width || colour.height_ != height) colour.Prepare(width, height, 3, 1);
    for (int v = 0; v < height; ++v) {
      std::memcpy(colour.PointerAt<uint8_t>(0, v), rgb.ptr<uint8_t>(v), width * 3);
    }
  }
  SetOpenMpThreads(options.open3d_threads > 0
                       ? options.open3d_threads
                       : static_cast<int>(std::max(1u, std::thread::hardware_concurrency())));
  try {
    const o3d::camera::PinholeCameraIntrinsic intrinsic(width, height, fx, fy, cx, cy);
    // Open3D's extrinsic is world-to-camera: X_CW.
    const Eigen::Matrix4d X_CW = X_WC.inverse().matrix();
    impl_->volume->Integrate(impl_->rgbd, intrinsic, X_CW);
  } catch (const std::exception& e) {
    return absl::InternalError(absl::StrCat("Open3D TSDF integration failed: ", e.what()));
  }
  return integrated;
}

absl::StatusOr<scene::PlyData> TsdfVolume::ExtractMesh() const {
  std::shared_ptr<o3d::geometry::TriangleMesh> mesh;
  try {
    mesh = impl_->volume->ExtractTriangleMesh();
  } catch (const std::exception& e) {
    return absl::InternalError(absl::StrCat("Open3D mesh extraction failed: ", e.what()));
  }
  scene::PlyData data;
  data.vertices.reserve(mesh->vertices_.size());
  for (const auto& p : mesh->vertices_) data.vertices.push_back(p.cast<float>());
  data.triangles.assign(mesh->triangles_.begin(), mesh->triangles_.end());
  if (mesh->vertex_colors_.size() == mesh->vertices_.size() && impl_->options.integrate_colour) {
    data.colours.reserve(mesh->vertex_colors_.size());
    for (const auto& c : mesh->vertex_colors_) {
      std::array<unsigned char, 3> rgb;
      for (int i = 0; i < 3; ++i) {
        rgb[i] = static_cast<unsigned char>(std::clamp(std::lround(c[i] * 255.0), 0L, 255L));
      }
      data.colours.push_back(rgb);
    }
  }
  return data;
}

absl::StatusOr<scene::PlyData> FuseScene(const scene::SceneLog& log, const FusionOptions& options,
                                         FusionSummary* summary_out,
                                         const FusionProgress& progress) {
  FusionSummary summary;
  const std::vector<int> indices = log.FrameIndices();
  summary.frames_total = static_cast<int>(indices.size());
  const std::string scene = log.scene_dir().string();
  if (indices.empty()) {
    return absl::FailedPreconditionError(
        absl::StrFormat("scene %s has no frames in pose_data.yaml", scene));
  }
  std::vector<int> with_images;
  for (int index : indices) {
    if (log.HasImages(index)) with_images.push_back(index);
  }
  if (static_cast<int>(with_images.size()) < options.min_frames) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "scene %s has %d frame(s) with images (of %d poses); fusion needs at least %d views", scene,
        with_images.size(), indices.size(), options.min_frames));
  }
  DON_ASSIGN_OR_RETURN(std::unique_ptr<TsdfVolume> volume, TsdfVolume::Create(options));
  const geometry::PinholeCamera& camera = log.camera();

  // Overlap bookkeeping: which 2 cm cells each frame sees (every 8th pixel), and by how many.
  constexpr double kCell_m = 0.02;
  constexpr int kStride = 8;
  std::unordered_map<Eigen::Vector3i, int, CellHash> frames_per_cell;
  int frames_with_depth = 0;
  for (size_t i = 0; i < with_images.size(); ++i) {
    const int index = with_images[i];
    auto start = std::chrono::steady_clock::now();
    DON_ASSIGN_OR_RETURN(const cv::Mat depth_mm, log.ReadDepthMm(index));
    cv::Mat rgb;
    if (options.integrate_colour) {
      DON_ASSIGN_OR_RETURN(rgb, log.ReadRgb(index));
    }
    DON_ASSIGN_OR_RETURN(const geometry::RigidTransform X_WC, log.X_WC(index));
    summary.read_seconds += SecondsSince(start);
    start = std::chrono::steady_clock::now();
    DON_ASSIGN_OR_RETURN(const int pixels, volume->Integrate(depth_mm, rgb, camera, X_WC));
    summary.integrate_seconds += SecondsSince(start);
    if (progress) progress(static_cast<int>(i) + 1, static_cast<int>(with_images.size()));
    if (pixels == 0) continue;
    ++frames_with_depth;
    summary.pixels_integrated += pixels;
    std::unordered_set<Eigen::Vector3i, CellHash> cells;
    for (int v = kStride / 2; v < depth_mm.rows; v += kStride) {
      for (int u = kStride / 2; u < depth_mm.cols; u += kStride) {
        const uint16_t z_mm = depth_mm.at<uint16_t>(v, u);
        if (z_mm == 0 || z_mm > options.max_depth_m * 1000.0) continue;
        const Eigen::Vector3d p_W =
            X_WC * camera.BackProject(Eigen::Vector2d(u, v), z_mm * 1e-3);
        if (!options.Keeps(p_W)) continue;
        cells.insert((p_W / kCell_m).array().floor().cast<int>());
      }
    }
    for (const auto& cell : cells) ++frames_per_cell[cell];
  }
  if (summary_out) *summary_out = summary;
  if (frames_with_depth == 0) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "scene %s: none of its %d frames has valid depth within %.2f m inside the fusion bounds",
        scene, with_images.size(), options.max_depth_m));
  }
  if (frames_with_depth < options.min_frames) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "scene %s: only %d of %d frames have valid depth in the fusion bounds; fusion needs at "
        "least %d views",
        scene, frames_with_depth, with_images.size(), options.min_frames));
  }
  int shared_cells = 0;
  for (const auto& [cell, count] : frames_per_cell) shared_cells += count >= 2;
  if (shared_cells == 0) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "scene %s: the %d frames' views never overlap (no 2 cm cell is seen by two frames); "
        "check the camera poses",
        scene, frames_with_depth));
  }
  summary.frames_used = frames_with_depth;
  const auto start = std::chrono::steady_clock::now();
  DON_ASSIGN_OR_RETURN(scene::PlyData mesh, volume->ExtractMesh());
  summary.extract_seconds = SecondsSince(start);
  if (summary_out) *summary_out = summary;
  if (mesh.triangles.empty()) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "scene %s: fusing %d frames gave an empty mesh (voxel %.1f mm)", scene, frames_with_depth,
        options.voxel_size_m * 1000));
  }
  return mesh;
}

}  // namespace don::fusion
