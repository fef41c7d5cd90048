#include "core/fusion/change_detection.h"

#include <algorithm>
#include <cmath>
#include <exception>
#include <numeric>
#include <optional>
#include <string>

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
#include "Eigen/Dense"

namespace don::fusion {
namespace {

struct Plane {
  Eigen::Vector3d normal_W;
  double offset = 0;
  int inliers = 0;
  double rms_m = 0;
};

pcl::PointCloud<pcl::PointXYZ>::Ptr Subsample(const scene::PlyData& mesh, int max_points,
                                              size_t* step_out) {
  const size_t n = mesh.vertices.size();
  const size_t step = std::max<size_t>(1, n / std::max(1, max_points));
  pcl::PointCloud<pcl::PointXYZ>::Ptr cloud(new pcl::PointCloud<pcl::PointXYZ>);
  for (size_t i = 0; i < n; i += step) {
    const Eigen::Vector3f& p = mesh.vertices[i];
    cloud->push_back(pcl::PointXYZ(p.x(), p.y(), p.z()));
  }
  *step_out = step;
  return cloud;
}

// RANSAC on `cloud`: a plane (perpendicular to `axis` within `eps_angle` when given), unit
// normal; nullopt when none is found.
std::optional<Plane> FitPlane(const pcl::PointCloud<pcl::PointXYZ>::Ptr& cloud,
                              const ChangeDetectionOptions& options,
                              const std::optional<Eigen::Vector3d>& axis,
                              pcl::PointIndices* inliers) {
  pcl::ModelCoefficients coefficients;
  pcl::SACSegmentation<pcl::PointXYZ> segmentation;
  segmentation.setOptimizeCoefficients(true);
  if (axis) {
    segmentation.setModelType(pcl::SACMODEL_PERPENDICULAR_PLANE);
    segmentation.setAxis(axis->cast<float>());
    segmentation.setEpsAngle(options.max_tilt_rad);
  } else {
    segmentation.setModelType(pcl::SACMODEL_PLANE);
  }
  segmentation.setMethodType(pcl::SAC_RANSAC);
  segmentation.setDistanceThreshold(options.plane_distance_m);
  segmentation.setMaxIterations(options.ransac_iterations);
  segmentation.setInputCloud(cloud);
  segmentation.segment(*inliers, coefficients);
  if (inliers->indices.size() < 3 || coefficients.values.size() != 4) return std::nullopt;
  Plane plane;
  plane.normal_W = Eigen::Vector3d(coefficients.values[0], coefficients.values[1],
                                   coefficients.values[2]);
  const double norm = plane.normal_W.norm();
  if (!(norm > 0)) return std::nullopt;
  plane.normal_W /= norm;
  plane.offset = coefficients.values[3] / norm;
  return plane;
}

void Flip(Plane* plane) {
  plane->normal_W = -plane->normal_W;
  plane->offset = -plane->offset;
}

// Orients the normal toward the cameras (or, without them, toward the side most points are on).
void OrientUp(const pcl::PointCloud<pcl::PointXYZ>& cloud, const ChangeDetectionOptions& options,
              Plane* plane) {
  if (options.up_W) {
    if (plane->normal_W.dot(*options.up_W) < 0) Flip(plane);
    return;
  }
  int above = 0, below = 0;
  if (!options.camera_positions_W.empty()) {
    for (const Eigen::Vector3d& c : options.camera_positions_W) {
      (plane->normal_W.dot(c) + plane->offset > 0 ? above : below)++;
    }
  } else {
    for (const pcl::PointXYZ& point : cloud.points) {
      const double h = plane->normal_W.dot(point.getVector3fMap().cast<double>()) + plane->offset;
      if (std::abs(h) > options.plane_distance_m) (h > 0 ? above : below)++;
    }
  }
  if (below > above) Flip(plane);
}

// Inlier extents along the two in-plane principal axes, and the RMS distance to the plane.
void InPlaneExtent(const pcl::PointCloud<pcl::PointXYZ>& cloud, const pcl::PointIndices& inliers,
                   Plane* plane, Eigen::Vector2d* extent) {
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (int i : inliers.indices) mean += cloud.points[i].getVector3fMap().cast<double>();
  mean /= inliers.indices.size();
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();
  double sum_sq = 0;
  for (int i : inliers.indices) {
    const Eigen::Vector3d p = cloud.points[i].getVector3fMap().cast<double>();
    covariance += (p - mean) * (p - mean).transpose();
    const double distance = plane->normal_W.dot(p) + plane->offset;
    sum_sq += distance * distance;
  }
  plane->rms_m = std::sqrt(sum_sq / inliers.indices.size());
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> solver(covariance);
  // Eigenvalues ascending: columns 2 and 1 span the plane.
  const Eigen::Vector3d axis_a = solver.eigenvectors().col(2), axis_b = solver.eigenvectors().col(1);
  Eigen::Vector2d lo = Eigen::Vector2d::Constant(1e9), hi = Eigen::Vector2d::Constant(-1e9);
  for (int i : inliers.indices) {
    const Eigen::Vector3d p = cloud.points[i].getVector3fMap().cast<double>() - mean;
    const Eigen::Vector2d q(axis_a.dot(p), axis_b.dot(p));
    lo = lo.cwiseMin(q);
    hi = hi.cwiseMax(q);
  }
  *extent = hi - lo;
}

std::string Height(const Plane& plane) {
  return absl::StrFormat("normal (%.2f, %.2f, %.2f), offset %.3f m", plane.normal_W.x(),
                         plane.normal_W.y(), plane.normal_W.z(), plane.offset);
}

// Why `plane` cannot be the table, or "" when it can.
// `inliers` index `fitted`, the points the plane was fitted to; `all` is the whole subsample.
std::string RejectTable(const pcl::PointCloud<pcl::PointXYZ>& all,
                        const pcl::PointCloud<pcl::PointXYZ>& fitted,
                        const pcl::PointIndices& inliers, const ChangeDetectionOptions& options,
                        Plane* plane) {
  OrientUp(all, options, plane);
  Eigen::Vector2d extent;
  InPlaneExtent(fitted, inliers, plane, &extent);
  if (options.up_W) {
    const double tilt = std::acos(std::clamp(plane->normal_W.dot(*options.up_W), -1.0, 1.0));
    if (tilt > options.max_tilt_rad) {
      return absl::StrFormat("the plane (%s) is tilted %.1f degrees from the given up",
                             Height(*plane), tilt * 180 / M_PI);
    }
  } else {
    int below = 0;
    for (const pcl::PointXYZ& point : all.points) {
      below += plane->normal_W.dot(point.getVector3fMap().cast<double>()) + plane->offset <
               -options.below_tolerance_m;
    }
    const double fraction = static_cast<double>(below) / std::max<size_t>(1, all.size());
    if (fraction > options.max_below_fraction) {
      return absl::StrFormat(
          "the plane (%s, %d inliers) has %.0f%% of the reconstruction more than %.0f mm below "
          "it (a table has at most %.0f%%)",
          Height(*plane), plane->inliers, 100 * fraction, options.below_tolerance_m * 1e3,
          100 * options.max_below_fraction);
    }
  }
  if (extent.x() < options.min_table_extent_m || extent.y() < options.min_table_extent_m) {
    return absl::StrFormat(
        "the plane (%s, %d inliers) spans only %.3f x %.3f m; a table needs at least %.2f m "
        "along both axes",
        Height(*plane), plane->inliers, extent.x(), extent.y(), options.min_table_extent_m);
  }
  return "";
}

absl::StatusOr<Plane> FindTable(const scene::PlyData& mesh, const ChangeDetectionOptions& options) {
  size_t step = 1;
  const pcl::PointCloud<pcl::PointXYZ>::Ptr cloud =
      Subsample(mesh, options.ransac_max_points, &step);
  // Candidates: with a known up, one perpendicular fit; otherwise the largest planes in turn.
  pcl::PointCloud<pcl::PointXYZ>::Ptr remaining = cloud;
  const int candidates = options.up_W ? 1 : std::max(1, options.max_plane_candidates);
  std::string reasons;
  for (int k = 0; k < candidates && remaining->size() >= 3; ++k) {
    pcl::PointIndices inliers;
    std::optional<Plane> plane = FitPlane(remaining, options, options.up_W, &inliers);
    if (!plane) break;
    plane->inliers = static_cast<int>(inliers.indices.size() * step);
    const std::string reason = RejectTable(*cloud, *remaining, inliers, options, &*plane);
    if (reason.empty()) return *plane;
    absl::StrAppend(&reasons, reasons.empty() ? "" : "; ", reason);
    // Drop this plane's inliers and look for the next largest one.
    pcl::PointCloud<pcl::PointXYZ>::Ptr rest(new pcl::PointCloud<pcl::PointXYZ>);
    std::vector<char> is_inlier(remaining->size(), 0);
    for (int i : inliers.indices) is_inlier[i] = 1;
    for (size_t i = 0; i < remaining->size(); ++i) {
      if (!is_inlier[i]) rest->push_back(remaining->points[i]);
    }
    remaining = rest;
  }
  if (reasons.empty()) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "no table in view: RANSAC found no plane%s among %d mesh vertices",
        options.up_W ? absl::StrFormat(" within %.0f degrees of the given up",
                                       options.max_tilt_rad * 180 / M_PI)
                     : "",
        cloud->size()));
  }
  return absl::FailedPreconditionError(absl::StrCat(
      "no table in view: ", reasons,
      options.up_W ? "; check the up vector given (--up)"
                   : "; if the world's up is known, give it (don process --up X,Y,Z)"));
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
    const Eigen::Vector3d& centre = options.workspace_centre_W;
    const Eigen::Vector3d& up = plane->normal_W;
    const double radius_sq = options.workspace_radius_m * options.workspace_radius_m;
    for (int i = 0; i < n; ++i) {
      const Eigen::Vector3d p = mesh.vertices[i].cast<double>();
      height[i] = up.dot(p) + plane->offset;
      const Eigen::Vector3d from_centre = p - centre;
      if ((from_centre - up * up.dot(from_centre)).squaredNorm() > radius_sq) continue;
      if (height[i] > options.min_height_m && height[i] < options.max_height_m) {
        seeds.push_back(i);
      } else if (height[i] > options.grow_min_height_m && height[i] <= options.min_height_m) {
        near_table.push_back(i);
      }
    }
    if (seeds.empty()) {
      return absl::FailedPreconditionError(absl::StrFormat(
          "no object found: no reconstructed point lies %.0f-%.0f mm above the table (plane %s) "
          "within %.2f m of the workspace centre (%.3f, %.3f, %.3f) along the table; to search "
          "elsewhere give --workspace-centre X,Y,Z and --workspace-radius-m (don process, donctl "
          "scenes process; ProcessSceneRequest.workspace_centre_w)",
          options.min_height_m * 1e3, options.max_height_m * 1e3, Height(*plane),
          options.workspace_radius_m, centre.x(), centre.y(), centre.z()));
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
          "cluster (tolerance %.0f mm) has the %d points an object needs (a smaller or another "
          "workspace: --workspace-centre X,Y,Z, --workspace-radius-m)",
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
