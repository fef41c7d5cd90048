#include "core/fusion/cloud_mask.h"

#include <exception>

#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/point_types.h>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"

namespace don::fusion {

absl::StatusOr<cv::Mat> LabelDepthImage(const std::vector<Eigen::Vector3f>& points_W,
                                        const std::vector<int>& labels, const cv::Mat& depth_mm,
                                        const geometry::PinholeCamera& camera,
                                        const geometry::RigidTransform& X_WC,
                                        double max_distance_m) {
  if (points_W.empty()) return absl::InvalidArgumentError("the point cloud is empty");
  if (points_W.size() != labels.size()) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "%d points but %d labels", points_W.size(), labels.size()));
  }
  if (depth_mm.type() != CV_16UC1 || depth_mm.cols != camera.width() ||
      depth_mm.rows != camera.height()) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "depth image is %dx%d (type %d); expected CV_16UC1 of %dx%d", depth_mm.cols,
        depth_mm.rows, depth_mm.type(), camera.width(), camera.height()));
  }
  for (int label : labels) {
    if (label < 0 || label > 255) {
      return absl::InvalidArgumentError(absl::StrCat("label ", label, " is outside 0..255"));
    }
  }
  cv::Mat mask(camera.height(), camera.width(), CV_8UC1, cv::Scalar(0));
  try {
    pcl::PointCloud<pcl::PointXYZ>::Ptr cloud(new pcl::PointCloud<pcl::PointXYZ>);
    cloud->reserve(points_W.size());
    for (const Eigen::Vector3f& p : points_W) cloud->push_back(pcl::PointXYZ(p.x(), p.y(), p.z()));
    pcl::KdTreeFLANN<pcl::PointXYZ> tree;
    tree.setInputCloud(cloud);
    std::vector<int> nearest(1);
    std::vector<float> distance_sq(1);
    const float max_sq = static_cast<float>(max_distance_m * max_distance_m);
    for (int v = 0; v < camera.height(); ++v) {
      const uint16_t* depth_row = depth_mm.ptr<uint16_t>(v);
      uint8_t* mask_row = mask.ptr<uint8_t>(v);
      for (int u = 0; u < camera.width(); ++u) {
        if (depth_row[u] == 0) continue;
        const Eigen::Vector3d p_W =
            X_WC * camera.BackProject(Eigen::Vector2d(u, v), depth_row[u] * 1e-3);
        const pcl::PointXYZ query(p_W.x(), p_W.y(), p_W.z());
        if (tree.nearestKSearch(query, 1, nearest, distance_sq) == 1 && distance_sq[0] <= max_sq) {
          mask_row[u] = static_cast<uint8_t>(labels[nearest[0]]);
        }
      }
    }
  } catch (const std::exception& e) {
    return absl::InternalError(absl::StrCat("PCL failed while labelling a depth image: ", e.what()));
  }
  return mask;
}

}  // namespace don::fusion
