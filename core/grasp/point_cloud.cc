#include "core/grasp/point_cloud.h"

#include <cmath>
#include <exception>

#include "absl/strings/str_format.h"
#include "pcl/filters/voxel_grid.h"
#include "pcl/point_cloud.h"
#include "pcl/point_types.h"

namespace don::grasp {

absl::StatusOr<std::vector<Eigen::Vector3f>> FusePointCloud(
    const std::vector<robot::RgbdFrame>& frames, const geometry::PinholeCamera& camera,
    const PointCloudOptions& options) {
  if (frames.empty()) return absl::InvalidArgumentError("no frames to fuse");
  if (!(options.voxel_size_m > 0) || options.pixel_stride < 1) {
    return absl::InvalidArgumentError(
        absl::StrFormat("voxel_size_m %g must be > 0 and pixel_stride %d >= 1",
                        options.voxel_size_m, options.pixel_stride));
  }
  if (!std::isfinite(options.crop_radius_m) ||
      (options.crop_radius_m > 0 && !options.crop_centre_W.allFinite())) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "crop_radius_m %g must be finite, and the crop centre (%g, %g, %g) finite when it is > 0",
        options.crop_radius_m, options.crop_centre_W.x(), options.crop_centre_W.y(),
        options.crop_centre_W.z()));
  }
  const bool ball_crop = options.crop_radius_m > 0;
  const Eigen::Vector3f crop_centre = options.crop_centre_W.cast<float>();
  const float crop_squared = static_cast<float>(options.crop_radius_m * options.crop_radius_m);
  // Back-project every valid pixel; rays are per pixel and shared by all frames.
  std::vector<Eigen::Vector3f> rays_C(static_cast<size_t>(camera.width()) * camera.height());
  for (int v = 0; v < camera.height(); v += options.pixel_stride) {
    for (int u = 0; u < camera.width(); u += options.pixel_stride) {
      rays_C[static_cast<size_t>(v) * camera.width() + u] =
          camera.Ray(Eigen::Vector2d(u, v)).cast<float>();
    }
  }
  pcl::PointCloud<pcl::PointXYZ>::Ptr raw(new pcl::PointCloud<pcl::PointXYZ>);
  for (size_t f = 0; f < frames.size(); ++f) {
    const cv::Mat& depth = frames[f].depth_mm;
    if (depth.type() != CV_16UC1 || depth.cols != camera.width() || depth.rows != camera.height()) {
      return absl::InvalidArgumentError(
          absl::StrFormat("frame %d: depth is %dx%d of OpenCV type %d, expected %dx%d CV_16UC1", f,
                          depth.cols, depth.rows, depth.type(), camera.width(), camera.height()));
    }
    const Eigen::Matrix3f R_WC = frames[f].X_WC.linear().cast<float>();
    const Eigen::Vector3f p_WC = frames[f].X_WC.translation().cast<float>();
    for (int v = 0; v < depth.rows; v += options.pixel_stride) {
      const uint16_t* row = depth.ptr<uint16_t>(v);
      for (int u = 0; u < depth.cols; u += options.pixel_stride) {
        if (row[u] == 0) continue;
        const double depth_m = row[u] * 1e-3;
        if (depth_m < options.min_depth_m || depth_m > options.max_depth_m) continue;
        const Eigen::Vector3f p_W =
            R_WC * (rays_C[static_cast<size_t>(v) * depth.cols + u] * static_cast<float>(depth_m)) +
            p_WC;
        if (options.crop_W && !options.crop_W->contains(p_W.cast<double>())) continue;
        if (ball_crop && (p_W - crop_centre).squaredNorm() > crop_squared) continue;
        raw->push_back(pcl::PointXYZ(p_W.x(), p_W.y(), p_W.z()));
      }
    }
  }
  std::vector<Eigen::Vector3f> points_W;
  if (raw->empty()) return points_W;
  pcl::PointCloud<pcl::PointXYZ> downsampled;
  try {
    pcl::VoxelGrid<pcl::PointXYZ> grid;
    grid.setInputCloud(raw);
    const float leaf = static_cast<float>(options.voxel_size_m);
    grid.setLeafSize(leaf, leaf, leaf);
    grid.filter(downsampled);
  } catch (const std::exception& e) {
    return absl::InternalError(absl::StrFormat("PCL voxel grid failed: %s", e.what()));
  }
  points_W.reserve(downsampled.size());
  for (const pcl::PointXYZ& p : downsampled) points_W.emplace_back(p.x, p.y, p.z);
  return points_W;
}

}  // namespace don::grasp
