#include "core/fusion/change_detection.h"

#include <algorithm>
#include <cmath>
#include <exception>
#include <numeric>

#include <pcl/ModelCoefficients.h>
#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/point_types.h>
#include <pcl/sample_consensus/method_types.h>
#include <pcl/sample_consensus/model_types.h>
#include <pcl/search/kdtree.h>
#include <pcl/segmentation/extract_clusters.h>
#include <pcl/segmentation/sac_segmentation.h>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"

namespace don::fusion {
namespace {

struct Plane {
  Eigen::Vector3d normal_W;
  double offset = 0;
  int inliers = 0;
  double rms_m = 0;
};

absl::StatusOr<Plane> FindTable(const scene::PlyData& mesh, const ChangeDetectionOptions& options) {
  const size_t n = mesh.vertices.size();
  const size_t step = std::max<size_t>(1, n / std::max(1, options.ransac_max_points));
  pcl::PointCloud<pcl::PointXYZ>::Ptr cloud(new pcl::PointCloud<pcl::PointXYZ>);
  for (size_t i = 0; i < n; i += step) {
    const Eigen::Vector3f& p = mesh.vertices[i];
    cloud->push_back(pcl::PointXYZ(p.x(), p.y(), p.z()));
  }
  pcl::ModelCoefficients coefficients;
  pcl::PointIndices inliers;
  pcl::SACSegmentation<pcl::PointXYZ> segmentation;
  segmentation.setOptimizeCoefficients(true);
  segmentation.setModelType(pcl::SACMODEL_PERPENDICULAR_PLANE);
  segmentation.setMethodType(pcl::SAC_RANSAC);
  segmentation.setAxis(Eigen::Vector3f::UnitZ());
  segmentation.setEpsAngle(options.max_tilt_rad);
  segmentation.setDistanceThreshold(options.plane_distance_m);
  segmentation.setMaxIterations(options.ransac_iterations);
  segmentation.setInputCloud(cloud);
  segmentation.segment(inliers, coefficients);
  if (inliers.indices.size() < 3 || coefficients.values.size() != 4) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "no table in view: RANSAC found no plane within %.0f degrees of horizontal among %d "
        "mesh vertices",
        options.max_tilt_rad * 180 / M_PI, cloud->size()));
  }
  Plane plane;
  plane.normal_W = Eigen::Vector3d(coefficients.values[0], coefficients.values[1],
                                   coefficients.values[2]);
  plane.offset = coefficients.values[3];
  const double norm = plane.normal_W.norm();
  plane.normal_W /= norm;
  plane.offset /= norm;
  if (plane.normal_W.z() < 0) {
    plane.normal_W = -plane.normal_W;
    plane.offset = -plane.offset;
  }
  const double tilt = std::acos(std::clamp(plane.normal_W.z(), -1.0, 1.0));
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(1e9), hi = Eigen::Vector3d::Constant(-1e9);
  double sum_sq = 0;
  for (int i : inliers.indices) {
    const Eigen::Vector3d p = cloud->points[i].getVector3fMap().cast<double>();
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
    const double distance = plane.normal_W.dot(p) + plane.offset;
    sum_sq += distance * distance;
  }
  plane.inliers = static_cast<int>(inliers.indices.size() * step);
  plane.rms_m = std::sqrt(sum_sq / inliers.indices.size());
  const Eigen::Vector3d extent = hi - lo;
  if (tilt > options.max_tilt_rad || extent.x() < options.min_table_extent_m ||
      extent.y() < options.min_table_extent_m) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "no table in view: the largest horizontal plane (height %.3f m, tilt %.1f degrees, %d "
        "inliers) spans only %.3f x %.3f m; a table needs at least %.2f m in x and y",
        -plane.offset / plane.normal_W.z(), tilt * 180 / M_PI, plane.inliers, extent.x(),
        extent.y(), options.min_table_extent_m));
  }
  return plane;
}

}  // namespace

absl::StatusOr<ChangeDetectionResult> DetectObjects(const scene::PlyData& mesh,
                                                    const ChangeDetectionOptions& options) {
  if (mesh.vertices.empty()) {
    return absl::FailedPreconditionError("change detection: the reconstruction has no vertices");
  }
  ChangeDetectionResult result;
  try {
    absl::StatusOr<Plane> plane = FindTable(mesh, options);
    if (!plane.ok()) return plane.status();
    result.table_normal_W = plane->normal_W;
    result.table_offset = plane->offset;
    result.table_inliers = plane->inliers;
    result.table_rms_m = plane->rms_m;

    const int n = static_cast<int>(mesh.vertices.size());
    std::vector<double> height(n);
    std::vector<int> seeds, near_table;
    const Eigen::Vector2d centre = options.workspace_centre_W.head<2>();
    for (int i = 0; i < n; ++i) {
      const Eigen::Vector3d p = mesh.vertices[i].cast<double>();
      height[i] = plane->normal_W.dot(p) + plane->offset;
      if ((p.head<2>() - centre).cwiseAbs().maxCoeff() > options.workspace_half_size_m) continue;
      if (height[i] > options.min_height_m && height[i] < options.max_height_m) {
        seeds.push_back(i);
      } else if (height[i] > options.grow_min_height_m && height[i] <= options.min_height_m) {
        near_table.push_back(i);
      }
    }
    if (seeds.empty()) {
      return absl::FailedPreconditionError(absl::StrFormat(
          "no object found: no reconstructed point lies %.0f-%.0f mm above the table (plane "
          "height %.3f m) inside the %.2f m workspace square around (%.2f, %.2f)",
          options.min_height_m * 1e3, options.max_height_m * 1e3,
          -plane->offset / plane->normal_W.z(), 2 * options.workspace_half_size_m, centre.x(),
          centre.y()));
    }
    pcl::PointCloud<pcl::PointXYZ>::Ptr cloud(new pcl::PointCloud<pcl::PointXYZ>);
    cloud->reserve(seeds.size());
    for (int i : seeds) {
      const Eigen::Vector3f& p = mesh.vertices[i];
      cloud->push_back(pcl::PointXYZ(p.x(), p.y(), p.z()));
    }
    pcl::search::KdTree<pcl::PointXYZ>::Ptr tree(new pcl::search::KdTree<pcl::PointXYZ>);
    tree->setInputCloud(cloud);
    std::vector<pcl::PointIndices> clusters;
    pcl::EuclideanClusterExtraction<pcl::PointXYZ> extraction;
    extraction.setClusterTolerance(options.cluster_tolerance_m);
    extraction.setMinClusterSize(options.min_cluster_vertices);
    extraction.setMaxClusterSize(std::numeric_limits<int>::max());
    extraction.setSearchMethod(tree);
    extraction.setInputCloud(cloud);
    extraction.extract(clusters);
    if (clusters.empty()) {
      return absl::FailedPreconditionError(absl::StrFormat(
          "no object found: %d reconstructed points lie above the table in the workspace, but no "
          "cluster (tolerance %.0f mm) has the %d points an object needs",
          seeds.size(), options.cluster_tolerance_m * 1e3, options.min_cluster_vertices));
    }
    std::stable_sort(clusters.begin(), clusters.end(),
                     [](const pcl::PointIndices& a, const pcl::PointIndices& b) {
                       return a.indices.size() > b.indices.size();
                     });
    result.vertex_label.assign(n, 0);
    pcl::PointCloud<pcl::PointXYZ>::Ptr labelled(new pcl::PointCloud<pcl::PointXYZ>);
    std::vector<int> labelled_id;
    for (size_t c = 0; c < clusters.size(); ++c) {
      for (int k : clusters[c].indices) {
        result.vertex_label[seeds[k]] = static_cast<int>(c) + 1;
        labelled->push_back(cloud->points[k]);
        labelled_id.push_back(static_cast<int>(c) + 1);
      }
    }
    // Grow each object down to the table contact.
    if (!near_table.empty()) {
      pcl::KdTreeFLANN<pcl::PointXYZ> kdtree;
      kdtree.setInputCloud(labelled);
      std::vector<int> nearest(1);
      std::vector<float> distance_sq(1);
      const float tolerance_sq =
          static_cast<float>(options.cluster_tolerance_m * options.cluster_tolerance_m);
      for (int i : near_table) {
        const Eigen::Vector3f& p = mesh.vertices[i];
        if (kdtree.nearestKSearch(pcl::PointXYZ(p.x(), p.y(), p.z()), 1, nearest, distance_sq) ==
                1 &&
            distance_sq[0] <= tolerance_sq) {
          result.vertex_label[i] = labelled_id[nearest[0]];
        }
      }
    }
    result.objects.resize(clusters.size());
    for (size_t c = 0; c < clusters.size(); ++c) {
      DetectedObject& object = result.objects[c];
      object.id = static_cast<int>(c) + 1;
      object.min_W = Eigen::Vector3d::Constant(1e9);
      object.max_W = Eigen::Vector3d::Constant(-1e9);
    }
    for (int i = 0; i < n; ++i) {
      const int label = result.vertex_label[i];
      if (label == 0) continue;
      DetectedObject& object = result.objects[label - 1];
      const Eigen::Vector3d p = mesh.vertices[i].cast<double>();
      ++object.num_vertices;
      object.centroid_W += p;
      object.min_W = object.min_W.cwiseMin(p);
      object.max_W = object.max_W.cwiseMax(p);
      object.height_m = std::max(object.height_m, height[i]);
    }
    for (DetectedObject& object : result.objects) object.centroid_W /= object.num_vertices;
    result.triangle_label.assign(mesh.triangles.size(), 0);
    for (size_t t = 0; t < mesh.triangles.size(); ++t) {
      for (int k = 0; k < 3; ++k) {
        const int vertex = mesh.triangles[t][k];
        if (vertex >= 0 && vertex < n && result.vertex_label[vertex] != 0) {
          result.triangle_label[t] = result.vertex_label[vertex];
          break;
        }
      }
    }
  } catch (const std::exception& e) {
    return absl::InternalError(absl::StrCat("PCL failed during change detection: ", e.what()));
  }
  return result;
}

}  // namespace don::fusion
