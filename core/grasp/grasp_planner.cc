#include "core/grasp/grasp_planner.h"

#include <algorithm>
#include <cmath>
#include <exception>
#include <limits>
#include <numeric>
#include <queue>
#include <random>
#include <utility>

#include "absl/strings/str_format.h"
#include "core/common/status_macros.h"
#include "pcl/features/normal_3d_omp.h"
#include "pcl/kdtree/kdtree_flann.h"
#include "pcl/surface/mls.h"
#include "pcl/point_cloud.h"
#include "pcl/point_types.h"

namespace don::grasp {
namespace {

constexpr double kDegPerRad = 180.0 / M_PI;

// An axis-aligned box in G.
struct BoxG {
  Eigen::Vector3d lo, hi;
  bool Contains(const Eigen::Vector3d& p_G, double margin) const {
    return (p_G.array() >= lo.array() - margin).all() && (p_G.array() <= hi.array() + margin).all();
  }
};

// The gripper's boxes in G with the fingers opening_m apart; sweep_m extends them toward -z (the
// approach sweep).
std::vector<BoxG> GripperBoxes(const GripperGeometry& g, double opening_m, double sweep_m) {
  const double h = opening_m / 2, fw = g.finger_width_m / 2, pw = g.palm_width_m / 2;
  const double th = g.finger_thickness_m, fl = g.finger_length_m, pd = g.palm_depth_m;
  return {
      {{-fw, h, -fl - sweep_m}, {fw, h + th, 0}},               // finger at +y
      {{-fw, -h - th, -fl - sweep_m}, {fw, -h, 0}},             // finger at -y
      {{-pw, -h - th, -fl - pd - sweep_m}, {pw, h + th, -fl}},  // palm
  };
}

// Lowest world z of a box in G posed at (R_WG, p_WG).
double MinWorldZ(const BoxG& box, const Eigen::Matrix3d& R_WG, const Eigen::Vector3d& p_WG) {
  double z = p_WG.z();
  for (int i = 0; i < 3; ++i) {
    z += std::min(R_WG(2, i) * box.lo[i], R_WG(2, i) * box.hi[i]);
  }
  return z;
}

// Step 1's radii around the target: `local` (seeds, partners, normals) and `obstacles` (what
// the swept gripper could reach from any pose with contacts within sample_radius_m).
std::pair<double, double> CloudRadii(const GraspPlannerOptions& options) {
  const GripperGeometry& g = options.gripper;
  const double m = options.collision_margin_m;
  const double local_radius =
      options.sample_radius_m + g.max_opening_m + options.normal_radius_m + 0.01;
  const double reach =
      std::sqrt(std::pow(g.finger_length_m + g.palm_depth_m + options.approach_distance_m + m, 2) +
                std::pow(g.max_opening_m / 2 + g.finger_thickness_m + m, 2) +
                std::pow(std::max(g.palm_width_m, g.finger_width_m) / 2 + m, 2));
  return {local_radius, options.sample_radius_m + g.max_opening_m / 2 + reach + 0.01};
}

double DistanceToSegment(const Eigen::Vector3d& p, const Eigen::Vector3d& a,
                         const Eigen::Vector3d& b) {
  const Eigen::Vector3d ab = b - a;
  const double t = std::clamp((p - a).dot(ab) / std::max(ab.squaredNorm(), 1e-18), 0.0, 1.0);
  return (p - (a + t * ab)).norm();
}

// Step 4d: one pad closing on the cloud. side +1: the finger at +y_G, moving along -y_G.
struct PadContact {
  bool touched = false;
  int rays = 0;
  double normal_deg = 0;  // the patch's mean normal off the closing axis
};
// `near` indexes the points that can reach the pad (the rest are skipped), in increasing order.
PadContact ClosePad(const std::vector<Eigen::Vector3d>& points,
                    const std::vector<Eigen::Vector3d>& unit_normals, const std::vector<int>& near,
                    const Eigen::Matrix3d& R_GW, const Eigen::Vector3d& origin_W, double side,
                    double half_opening, const GripperGeometry& g,
                    const GraspPlannerOptions& o) {
  const double spacing = o.pad_ray_spacing_m, r = o.pad_ray_radius_m;
  const int nx = 1 + static_cast<int>(std::ceil(g.finger_width_m / spacing - 1e-9));
  const int nz = 1 + static_cast<int>(std::ceil(g.pad_length_m / spacing - 1e-9));
  const double dx = g.finger_width_m / (nx - 1), dz = g.pad_length_m / (nz - 1);
  const double max_travel = 2 * half_opening;
  // Per ray: the travel to its first touch and the normal there.
  std::vector<double> travel(nx * nz, std::numeric_limits<double>::infinity());
  std::vector<Eigen::Vector3d> touched(nx * nz, Eigen::Vector3d::Zero());
  for (const int j : near) {
    const Eigen::Vector3d p_G = R_GW * (points[j] - origin_W);
    const double x = p_G.x() + g.finger_width_m / 2, z = -p_G.z();
    if (x < -r || x > g.finger_width_m + r || z < -r || z > g.pad_length_m + r) continue;
    const double t = half_opening - side * p_G.y();
    if (t < 0 || t > max_travel) continue;
    const int i_lo = std::max(0, static_cast<int>(std::ceil((x - r) / dx))),
              i_hi = std::min(nx - 1, static_cast<int>(std::floor((x + r) / dx)));
    const int k_lo = std::max(0, static_cast<int>(std::ceil((z - r) / dz))),
              k_hi = std::min(nz - 1, static_cast<int>(std::floor((z + r) / dz)));
    for (int i = i_lo; i <= i_hi; ++i) {
      for (int k = k_lo; k <= k_hi; ++k) {
        if (std::hypot(x - i * dx, z - k * dz) > r) continue;
        const int ray = i * nz + k;
        if (t < travel[ray]) {
          travel[ray] = t;
          touched[ray] = unit_normals[j];
        }
      }
    }
  }
  PadContact contact;
  const double first = *std::min_element(travel.begin(), travel.end());
  if (!std::isfinite(first)) return contact;
  contact.touched = true;
  const Eigen::Vector3d toward_pad = side * R_GW.row(1).transpose();  // y_G in W, times side
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  for (size_t ray = 0; ray < travel.size(); ++ray) {
    if (!std::isfinite(travel[ray]) || travel[ray] > first + o.pad_compliance_m) continue;
    const Eigen::Vector3d& n = touched[ray];
    if (!n.allFinite()) continue;
    sum += n.dot(toward_pad) >= 0 ? n : Eigen::Vector3d(-n);
    ++contact.rays;
  }
  contact.normal_deg =
      sum.norm() > 1e-9
          ? std::acos(std::clamp(sum.normalized().dot(toward_pad), -1.0, 1.0)) * kDegPerRad
          : 90.0;
  return contact;
}

// Step 1a: moving least squares (order 2) over radius_m.
// With threads > 1, PCL's threads append their chunks in the order they finish; the output is
// put back in the input's order (each input point gives at most one output point), so that the
// result does not depend on the number of threads.
absl::StatusOr<pcl::PointCloud<pcl::PointXYZ>::Ptr> Smooth(
    const pcl::PointCloud<pcl::PointXYZ>::Ptr& points, double radius_m, int threads) {
  pcl::PointCloud<pcl::PointXYZ>::Ptr smoothed(new pcl::PointCloud<pcl::PointXYZ>);
  if (points->size() < 3) {
    *smoothed = *points;
    return smoothed;
  }
  try {
    pcl::MovingLeastSquares<pcl::PointXYZ, pcl::PointXYZ> mls;
    mls.setInputCloud(points);
    mls.setSearchMethod(
        pcl::search::KdTree<pcl::PointXYZ>::Ptr(new pcl::search::KdTree<pcl::PointXYZ>));
    mls.setSearchRadius(radius_m);
    mls.setPolynomialOrder(2);
    mls.setComputeNormals(false);
    mls.setNumberOfThreads(threads);
    mls.process(*smoothed);
    if (threads > 1) {
      const std::vector<int>& input = mls.getCorrespondingIndices()->indices;
      if (input.size() != smoothed->size()) {
        return absl::InternalError(absl::StrFormat(
            "PCL moving least squares gave %d points for %d input indices", smoothed->size(),
            input.size()));
      }
      std::vector<int> order(input.size());
      std::iota(order.begin(), order.end(), 0);
      std::sort(order.begin(), order.end(), [&](int a, int b) { return input[a] < input[b]; });
      pcl::PointCloud<pcl::PointXYZ>::Ptr ordered(new pcl::PointCloud<pcl::PointXYZ>);
      ordered->reserve(order.size());
      for (int i : order) ordered->push_back((*smoothed)[i]);
      smoothed = ordered;
    }
  } catch (const std::exception& e) {
    return absl::InternalError(absl::StrFormat("PCL moving least squares failed: %s", e.what()));
  }
  return smoothed;
}

absl::Status CheckOptions(const GraspPlannerOptions& o) {
  const GripperGeometry& g = o.gripper;
  if (!(g.max_opening_m > 0 && g.finger_length_m > 0 && g.finger_width_m > 0 &&
        g.finger_thickness_m > 0 && g.palm_width_m > 0 && g.palm_depth_m > 0)) {
    return absl::InvalidArgumentError("gripper dimensions must be > 0");
  }
  if (!(o.sample_radius_m > 0 && o.normal_radius_m > 0 && o.line_radius_m > 0 &&
        o.max_samples > 0 && o.approach_samples > 0 && o.approach_distance_m >= 0 &&
        o.max_antipodal_deg > 0 && o.max_antipodal_deg < 90 && o.target_distance_scale_m > 0 &&
        o.antipodal_scale_deg > 0 && !o.contact_depths_m.empty())) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "bad grasp planner options: sample_radius_m %g, normal_radius_m %g, line_radius_m %g, "
        "max_samples %d, approach_samples %d, approach_distance_m %g, max_antipodal_deg %g, "
        "%d contact depths",
        o.sample_radius_m, o.normal_radius_m, o.line_radius_m, o.max_samples, o.approach_samples,
        o.approach_distance_m, o.max_antipodal_deg, static_cast<int>(o.contact_depths_m.size())));
  }
  if (!(o.max_unobserved_fraction >= 0 && o.max_unobserved_fraction <= 1 &&
        o.free_space_margin_m >= 0 && o.free_space_step_m >= 0.001)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "bad free-space options: max_unobserved_fraction %g (in [0, 1]), free_space_margin_m %g "
        "(>= 0), free_space_step_m %g (>= 0.001)",
        o.max_unobserved_fraction, o.free_space_margin_m, o.free_space_step_m));
  }
  if (!(g.pad_length_m > 0 && g.pad_length_m <= g.finger_length_m &&
        o.min_pad_support_m >= 0 && o.min_pad_support_m <= g.pad_length_m)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "pad_length_m %g must be in (0, the finger length %g] and min_pad_support_m %g in [0, "
        "pad_length_m]",
        g.pad_length_m, g.finger_length_m, o.min_pad_support_m));
  }
  if (!(o.max_pad_normal_deg > 0 && o.pad_ray_spacing_m >= 0.001 && o.pad_ray_radius_m > 0 &&
        o.pad_compliance_m >= 0)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "bad pad-contact options: max_pad_normal_deg %g (> 0), pad_ray_spacing_m %g (>= 0.001), "
        "pad_ray_radius_m %g (> 0), pad_compliance_m %g (>= 0)",
        o.max_pad_normal_deg, o.pad_ray_spacing_m, o.pad_ray_radius_m, o.pad_compliance_m));
  }
  if (!(o.threads >= 1 && o.threads <= 64)) {
    return absl::InvalidArgumentError(absl::StrFormat("threads %d outside [1, 64]", o.threads));
  }
  if (!(o.smooth_radius_m >= 0 && o.smooth_radius_m <= 0.05)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("smooth_radius_m %g outside [0, 0.05]", o.smooth_radius_m));
  }
  if (!std::isfinite(o.pre_grasp_clearance_m)) {
    return absl::InvalidArgumentError("pre_grasp_clearance_m is not finite");
  }
  if (!(o.wall_thickness_m >= 0 && o.wall_thickness_m <= 0.02 && o.wall_pinch_cost >= 0)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("wall_thickness_m %g outside [0, 0.02] or wall_pinch_cost %g < 0",
                        o.wall_thickness_m, o.wall_pinch_cost));
  }
  if (!(o.axis_directions >= 0 && o.axis_directions <= 180)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("axis_directions %d outside [0, 180]", o.axis_directions));
  }
  for (double depth : o.contact_depths_m) {
    if (!(depth >= 0 && depth < o.gripper.finger_length_m)) {
      return absl::InvalidArgumentError(
          absl::StrFormat("contact depth %g m outside [0, the finger length %g m)", depth,
                          o.gripper.finger_length_m));
    }
  }
  for (double depth : o.axis_depths_m) {
    if (!(depth >= 0 && depth <= 0.05)) {
      return absl::InvalidArgumentError(
          absl::StrFormat("axis depth %g m outside [0, 0.05]", depth));
    }
  }
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<std::vector<Eigen::Vector3f>> SmoothPoints(
    const std::vector<Eigen::Vector3f>& points_W, double radius_m, int threads) {
  if (!(radius_m > 0 && radius_m <= 0.05)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("smoothing radius %g m outside (0, 0.05]", radius_m));
  }
  if (!(threads >= 1 && threads <= 64)) {
    return absl::InvalidArgumentError(absl::StrFormat("threads %d outside [1, 64]", threads));
  }
  pcl::PointCloud<pcl::PointXYZ>::Ptr cloud(new pcl::PointCloud<pcl::PointXYZ>);
  for (const Eigen::Vector3f& p : points_W) {
    if (p.allFinite()) cloud->push_back(pcl::PointXYZ(p.x(), p.y(), p.z()));
  }
  DON_ASSIGN_OR_RETURN(const pcl::PointCloud<pcl::PointXYZ>::Ptr smoothed,
                       Smooth(cloud, radius_m, threads));
  std::vector<Eigen::Vector3f> out;
  out.reserve(smoothed->size());
  for (const pcl::PointXYZ& p : *smoothed) out.emplace_back(p.x, p.y, p.z);
  return out;
}

bool GripperContains(const geometry::RigidTransform& X_WG, const GripperGeometry& gripper,
                     const Eigen::Vector3d& p_W, double margin_m, double opening_m) {
  const Eigen::Vector3d p_G = X_WG.inverse() * p_W;
  const double opening =
      opening_m > 0 ? std::min(opening_m, gripper.max_opening_m) : gripper.max_opening_m;
  for (const BoxG& box : GripperBoxes(gripper, opening, 0.0)) {
    if (box.Contains(p_G, margin_m)) return true;
  }
  return false;
}

double PlannerCloudRadius(const GraspPlannerOptions& options) {
  const auto [local_radius, obstacle_radius] = CloudRadii(options);
  return std::max(local_radius, obstacle_radius);
}

namespace {

// What step 1 leaves: the object points near the target (seeds, partners, normals), their
// normals and k-d tree, and the obstacles the swept gripper could meet (nearest the target first:
// a colliding pose meets its first obstacle sooner; whether a pose collides, and its pad
// support, do not depend on the order).
struct PlannerCloud {
  pcl::PointCloud<pcl::PointXYZ>::Ptr local{new pcl::PointCloud<pcl::PointXYZ>};
  pcl::PointCloud<pcl::Normal> normals;
  pcl::KdTreeFLANN<pcl::PointXYZ> tree;
  std::vector<Eigen::Vector3d> points;        // local, as Eigen
  std::vector<Eigen::Vector3d> unit_normals;  // NaN where PCL had too few neighbours (step 4d)
  // Step 2b's normals (line_normal_radius_m; empty when it equals normal_radius_m): the target
  // lines' contacts and their pads' patches.
  pcl::PointCloud<pcl::Normal> line_normals;
  std::vector<Eigen::Vector3d> line_unit_normals;
  std::vector<Eigen::Vector3d> obstacles;

  const Eigen::Vector3d& point(int i) const { return points[i]; }
  Eigen::Vector3d normal(int i) const {
    const pcl::Normal& n = normals[i];
    return Eigen::Vector3d(n.normal_x, n.normal_y, n.normal_z);
  }
  bool HasNormal(int i) const { return normal(i).allFinite() && normal(i).norm() >= 0.5; }
  Eigen::Vector3d line_normal(int i) const {
    if (line_normals.empty()) return normal(i);
    const pcl::Normal& n = line_normals[i];
    return Eigen::Vector3d(n.normal_x, n.normal_y, n.normal_z);
  }
  bool HasLineNormal(int i) const {
    return line_normal(i).allFinite() && line_normal(i).norm() >= 0.5;
  }
  const std::vector<Eigen::Vector3d>& pad_normals(bool target_line) const {
    return target_line && !line_unit_normals.empty() ? line_unit_normals : unit_normals;
  }
};

std::vector<Eigen::Vector3d> UnitNormals(const pcl::PointCloud<pcl::Normal>& normals) {
  std::vector<Eigen::Vector3d> unit;
  unit.reserve(normals.size());
  for (const pcl::Normal& n : normals) {
    const Eigen::Vector3d v(n.normal_x, n.normal_y, n.normal_z);
    unit.push_back(v.allFinite() && v.norm() > 0.5 ? Eigen::Vector3d(v.normalized())
                                                   : Eigen::Vector3d::Constant(std::nan("")));
  }
  return unit;
}

// Steps 1 and 1a, and the normals. NOT_FOUND when no object point is near the target.
absl::Status PrepareCloud(const std::vector<Eigen::Vector3f>& cloud_W,
                          const Eigen::Vector3d& target_W, const GraspPlannerOptions& options,
                          PlannerCloud* out) {
  const auto [local_radius, obstacle_radius] = CloudRadii(options);
  for (const Eigen::Vector3f& p : cloud_W) {
    if (!p.allFinite() || p.z() < options.table_height_m + options.table_crop_m) continue;
    const double distance = (p.cast<double>() - target_W).norm();
    if (distance <= local_radius) {
      out->local->push_back(pcl::PointXYZ(p.x(), p.y(), p.z()));
      if (options.smooth_radius_m > 0) continue;  // the smoothed point is the obstacle
    }
    if (distance <= obstacle_radius) out->obstacles.push_back(p.cast<double>());
  }
  // 1a. Smoothing (smooth_radius_m > 0): moving least squares moves each local point onto a
  // quadratic fitted to its neighbours, so that the sensor's noise (a surface a few mm thick
  // in the fused cloud) neither blocks the closing fingers nor decides where a pad touches.
  if (options.smooth_radius_m > 0) {
    DON_ASSIGN_OR_RETURN(out->local, Smooth(out->local, options.smooth_radius_m, options.threads));
    for (const pcl::PointXYZ& p : *out->local) out->obstacles.emplace_back(p.x, p.y, p.z);
  }
  std::stable_sort(out->obstacles.begin(), out->obstacles.end(),
                   [&](const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
                     return (a - target_W).squaredNorm() < (b - target_W).squaredNorm();
                   });
  if (out->local->empty()) {
    return absl::NotFoundError(absl::StrFormat(
        "no grasp: no cloud points above the table within %.3f m of the target (%.3f, %.3f, "
        "%.3f)",
        local_radius, target_W.x(), target_W.y(), target_W.z()));
  }
  try {
    out->tree.setInputCloud(out->local);
    pcl::NormalEstimationOMP<pcl::PointXYZ, pcl::Normal> estimation(options.threads);
    estimation.setInputCloud(out->local);
    estimation.setSearchMethod(
        pcl::search::KdTree<pcl::PointXYZ>::Ptr(new pcl::search::KdTree<pcl::PointXYZ>));
    estimation.setRadiusSearch(options.normal_radius_m);
    estimation.compute(out->normals);
    if (options.axis_directions > 0 && !options.axis_depths_m.empty() &&
        options.line_normal_radius_m > 0 &&
        options.line_normal_radius_m != options.normal_radius_m) {
      estimation.setRadiusSearch(options.line_normal_radius_m);
      estimation.compute(out->line_normals);
    }
  } catch (const std::exception& e) {
    return absl::InternalError(absl::StrFormat("PCL normal estimation failed: %s", e.what()));
  }
  out->points.reserve(out->local->size());
  for (const pcl::PointXYZ& p : *out->local) out->points.emplace_back(p.x, p.y, p.z);
  if (options.max_pad_normal_deg < 90) {
    out->unit_normals = UnitNormals(out->normals);
    if (!out->line_normals.empty()) out->line_unit_normals = UnitNormals(out->line_normals);
  }
  return absl::OkStatus();
}

// Step 2's seeds: the local points within sample_radius_m of the target, at most max_samples of
// them, in index order. NOT_FOUND when there are none.
absl::StatusOr<std::vector<int>> SampleSeeds(const PlannerCloud& cloud,
                                             const Eigen::Vector3d& target_W,
                                             const GraspPlannerOptions& options) {
  std::vector<int> seeds;
  std::vector<float> squared_distances;
  cloud.tree.radiusSearch(pcl::PointXYZ(target_W.x(), target_W.y(), target_W.z()),
                          options.sample_radius_m, seeds, squared_distances);
  if (seeds.empty()) {
    return absl::NotFoundError(
        absl::StrFormat("no grasp: no cloud points within %.3f m of the target (%.3f, %.3f, %.3f)",
                        options.sample_radius_m, target_W.x(), target_W.y(), target_W.z()));
  }
  if (static_cast<int>(seeds.size()) > options.max_samples) {
    // Weighted sampling without replacement (Efraimidis-Spirakis: the largest u^(1/w)), with
    // weight 1 / max(r, 5 mm) at distance r from the target: about as many seeds per mm of
    // radius near the target as far from it, where uniform sampling of a surface would put
    // them in proportion to r (few within a centimetre of the target, where the grasp should
    // be).
    std::vector<std::pair<double, int>> keys;
    keys.reserve(seeds.size());
    std::mt19937 rng(options.seed);
    std::uniform_real_distribution<double> uniform(1e-12, 1.0);
    for (size_t i = 0; i < seeds.size(); ++i) {
      const double weight = 1.0 / std::max(std::sqrt(squared_distances[i]), 0.005f);
      keys.emplace_back(std::log(uniform(rng)) / weight, seeds[i]);
    }
    std::partial_sort(keys.begin(), keys.begin() + options.max_samples, keys.end(),
                      [](const auto& a, const auto& b) { return a.first > b.first; });
    seeds.resize(options.max_samples);
    for (int i = 0; i < options.max_samples; ++i) seeds[i] = keys[i].second;
  }
  std::sort(seeds.begin(), seeds.end());
  return seeds;
}

struct ContactPair {
  Eigen::Vector3d q, n, q2, n2;
  bool wall_pinch = false;
  bool target_line = false;  // step 2b's: its pads' patches use the line normals
};

// Step 2 and 2c: each point seed's partner on its normal line, and its wall pinch.
void AddPointSeedPairs(const PlannerCloud& cloud, const std::vector<int>& seeds,
                       const GraspPlannerOptions& options, GraspPlan* plan,
                       std::vector<ContactPair>* pairs) {
  const GripperGeometry& g = options.gripper;
  const double cos_antipodal = std::cos(options.max_antipodal_deg / kDegPerRad);
  // 2c: cloud points on a seed's normal line this close behind it are the wall's far face.
  const double wall_reach = options.wall_thickness_m + options.contact_margin_m;
  std::vector<int> neighbours;
  for (int seed : seeds) {
    ++plan->seeds;
    const Eigen::Vector3d q = cloud.point(seed);
    const Eigen::Vector3d n = cloud.normal(seed);
    if (!n.allFinite() || n.norm() < 0.5) {
      ++plan->no_opposite_contact;
      continue;
    }
    // The opposite contact: nearest point on the normal line with a parallel normal. A scan of
    // the local points is faster here than a k-d tree search of this radius (most of them).
    neighbours.clear();
    const double max_squared = g.max_opening_m * g.max_opening_m;
    for (int j = 0; j < static_cast<int>(cloud.points.size()); ++j) {
      if ((cloud.points[j] - q).squaredNorm() <= max_squared) neighbours.push_back(j);
    }
    int partner = -1;
    double partner_t = 0;
    // 2c: far-face points on either side of q.
    int behind_plus = 0, behind_minus = 0;
    // Their normals (turned to one sign of n), where seen: the far face's own orientation.
    Eigen::Vector3d behind_normal_plus = Eigen::Vector3d::Zero();
    Eigen::Vector3d behind_normal_minus = Eigen::Vector3d::Zero();
    for (int j : neighbours) {
      const Eigen::Vector3d d = cloud.point(j) - q;
      const double t = d.dot(n);
      if ((d - t * n).norm() > options.line_radius_m) continue;
      if (std::abs(t) > 0.001 && std::abs(t) <= wall_reach) {
        ++(t > 0 ? behind_plus : behind_minus);
        const Eigen::Vector3d nj = cloud.normal(j);
        if (nj.allFinite() && nj.norm() > 0.5) {
          (t > 0 ? behind_normal_plus : behind_normal_minus) += nj.dot(n) >= 0 ? nj : -nj;
        }
      }
      if (std::abs(t) < options.min_width_m) continue;
      const Eigen::Vector3d nj = cloud.normal(j);
      if (!nj.allFinite() || std::abs(nj.dot(n)) < cos_antipodal) continue;
      if (partner < 0 || std::abs(t) < std::abs(partner_t)) {
        partner = j;
        partner_t = t;
      }
    }
    if (options.wall_thickness_m > 0) {
      const double side = behind_minus > behind_plus ? -1.0 : 1.0;
      // The far face's normal where a view saw it (so that a wall whose faces are not parallel,
      // such as a tapering tongue, is checked for antipodality), else assumed parallel.
      const Eigen::Vector3d behind_normal = side > 0 ? behind_normal_plus : behind_normal_minus;
      const Eigen::Vector3d n2 = behind_normal.norm() > 0.5 ? behind_normal.normalized() : n;
      pairs->push_back({q, n, q + side * options.wall_thickness_m * n, n2, true});
      ++plan->wall_pinches;
    }
    if (partner < 0) {
      ++plan->no_opposite_contact;
      continue;
    }
    pairs->push_back({q, n, cloud.point(partner), cloud.normal(partner)});
  }
}

// Step 2b: pinches whose closing segment passes through the target. A point seed needs its
// partner on its own normal line, so a target on a top face (whose normal line leaves the object
// through the table) gets few pinches nearby; these lines lie across the object just under the
// target. Each line through target - s * n_t (n_t the target's normal, turned outward: away from
// the centroid of the points around it) along a direction y perpendicular to n_t, gives the
// outermost cloud points near the line on either side: where closing fingers would first touch.
void AddTargetLinePairs(const PlannerCloud& cloud, const std::vector<int>& seeds,
                        const Eigen::Vector3d& target_W, const GraspPlannerOptions& options,
                        GraspPlan* plan, std::vector<ContactPair>* pairs) {
  if (options.axis_directions <= 0 || options.axis_depths_m.empty()) return;
  const double h = options.gripper.max_opening_m / 2;
  std::vector<int> nearest(1);
  std::vector<float> nearest_distance(1), squared_distances;
  Eigen::Vector3d n_t = Eigen::Vector3d::UnitZ();
  const pcl::PointXYZ target_point(target_W.x(), target_W.y(), target_W.z());
  if (cloud.tree.nearestKSearch(target_point, 1, nearest, nearest_distance) > 0 &&
      cloud.normal(nearest[0]).allFinite() && cloud.normal(nearest[0]).norm() > 0.5) {
    n_t = cloud.normal(nearest[0]).normalized();
    // Outward: away from the centroid of the points around the target.
    Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
    for (int j : seeds) centroid += cloud.point(j);
    centroid /= static_cast<double>(seeds.size());
    if ((target_W - centroid).dot(n_t) < 0) n_t = -n_t;
  }
  const Eigen::Vector3d u1 = n_t.unitOrthogonal(), u2 = n_t.cross(u1);
  std::vector<int> near_line;
  for (double depth : options.axis_depths_m) {
    const Eigen::Vector3d o = target_W - depth * n_t;
    cloud.tree.radiusSearch(pcl::PointXYZ(o.x(), o.y(), o.z()), h, near_line, squared_distances);
    // Directions over half a turn: y and -y are the same line.
    for (int k = 0; k < options.axis_directions; ++k) {
      const double phi = M_PI * k / options.axis_directions;
      const Eigen::Vector3d y = std::cos(phi) * u1 + std::sin(phi) * u2;
      int lo = -1, hi = -1;
      double t_lo = 0, t_hi = 0;
      for (int j : near_line) {
        const Eigen::Vector3d d = cloud.point(j) - o;
        const double t = d.dot(y);
        if ((d - t * y).norm() > options.line_radius_m) continue;
        if (t > t_hi || hi < 0) {
          hi = j;
          t_hi = t;
        }
        if (t < t_lo || lo < 0) {
          lo = j;
          t_lo = t;
        }
      }
      ++plan->seeds;
      if (lo < 0 || hi < 0 || t_hi - t_lo < options.min_width_m || t_lo > 0 || t_hi < 0 ||
          !cloud.HasLineNormal(lo) || !cloud.HasLineNormal(hi)) {
        ++plan->no_opposite_contact;
        continue;
      }
      pairs->push_back({cloud.point(lo), cloud.line_normal(lo), cloud.point(hi),
                        cloud.line_normal(hi), false, true});
    }
  }
}

// Step 4c's views: X_CW and depth of each.
struct FreeSpaceView {
  geometry::RigidTransform X_CW;
  cv::Mat depth_mm;
};

// Steps 3-5 over the contact pairs: the approaches of each pair, their checks and costs.
class CandidateSearch {
 public:
  // The kKept lowest costs are kept (GraspPlan::feasible), kKeptRejected dropped poses.
  static constexpr int kKept = 20;
  static constexpr int kKeptRejected = 8;

  CandidateSearch(const PlannerCloud& cloud, const Eigen::Vector3d& target_W,
                  const GraspPlannerOptions& options, const DepthViews* views,
                  std::vector<FreeSpaceView> free_space_views, GraspPlan* plan)
      : cloud_(cloud),
        target_W_(target_W),
        options_(options),
        g_(options.gripper),
        views_(views),
        free_space_views_(std::move(free_space_views)),
        plan_(*plan) {}

  // The pair's poses with G's origin contact_depth beyond the contacts. first_pass: count width
  // and antipodal rejections (once per pair, not once per depth).
  void AddPair(const ContactPair& pair, double contact_depth, bool first_pass);

  std::vector<GraspCandidate>& feasible() { return feasible_; }

 private:
  // A pair after the width, antipodal and wall-pinch rules, with what its poses share.
  struct PairGeometry {
    Eigen::Vector3d q, q2, y, c;
    double width = 0, antipodal_deg = 0, target_distance = 0, opening = 0;
    bool wall_pinch = false;
    bool target_line = false;
    double Cost(const GraspPlannerOptions& o, double from_vertical_deg) const {
      return target_distance / o.target_distance_scale_m + antipodal_deg / o.antipodal_scale_deg +
             o.approach_weight * from_vertical_deg / 90.0 + (wall_pinch ? o.wall_pinch_cost : 0.0);
    }
  };
  // One pose's checks (4, 4b, 4c, 4d): nullptr when feasible, else the reason it is dropped
  // (and the blocking point in G for the cloud's); the pads' figures of 4d.
  const char* CheckPose(const PairGeometry& pair, const Eigen::Matrix3d& R_WG,
                        const Eigen::Vector3d& origin, Eigen::Vector3d* blocking_G,
                        double* pad_normal_deg, int* pad_rays);
  // Whether some view's depth ray passed p_W: it saw beyond p_W, so p_W is free.
  bool SeenFree(const Eigen::Vector3d& p_W) const;
  void Reject(const char* reason, const PairGeometry& pair, double cost, double contact_depth,
              double from_vertical_deg, const Eigen::Vector3d& blocking_G);
  bool Bounded(double cost) const {
    return static_cast<int>(kept_costs_.size()) >= kKept && cost >= kept_costs_.top();
  }

  const PlannerCloud& cloud_;
  const Eigen::Vector3d target_W_;
  const GraspPlannerOptions& options_;
  const GripperGeometry& g_;
  const DepthViews* views_;
  const std::vector<FreeSpaceView> free_space_views_;
  GraspPlan& plan_;
  std::vector<GraspCandidate> feasible_;
  std::priority_queue<double> kept_costs_;  // the kKept lowest costs so far (a max-heap)
  std::vector<int> pad_points_;             // step 4d's search, reused
  std::vector<float> pad_squared_distances_;
};

void CandidateSearch::AddPair(const ContactPair& contacts, double contact_depth,
                              bool first_pass) {
  const Eigen::Vector3d &n = contacts.n, &n2 = contacts.n2;
  PairGeometry pair;
  pair.q = contacts.q;
  pair.q2 = contacts.q2;
  pair.wall_pinch = contacts.wall_pinch;
  pair.target_line = contacts.target_line;
  // The closing axis: the two normals averaged (each turned to point from q to q'), which is
  // less noisy than the direction q -> q' between two noisy points.
  const Eigen::Vector3d q_to_q2 = pair.q2 - pair.q;
  const Eigen::Vector3d y = ((n.dot(q_to_q2) >= 0 ? n : Eigen::Vector3d(-n)) +
                             (n2.dot(q_to_q2) >= 0 ? n2 : Eigen::Vector3d(-n2)))
                                .normalized();
  pair.y = y;
  pair.width = q_to_q2.dot(y);
  pair.antipodal_deg =
      std::acos(std::min(std::min(std::abs(n.dot(y)), std::abs(n2.dot(y))), 1.0)) * kDegPerRad;
  if (pair.width > g_.max_opening_m - 2 * options_.contact_margin_m) {
    plan_.too_wide += first_pass;
    return;
  }
  if (pair.antipodal_deg > options_.max_antipodal_deg) {
    plan_.not_antipodal += first_pass;
    return;
  }
  // Two points of one face side by side (a target line along a thin wall) have parallel
  // normals but are no pair across the object: closing along y, the fingers straddle the face
  // between them, which is a wall pinch (or nothing, when wall pinches are off).
  const double segment_deg =
      std::acos(std::min(pair.width / std::max(q_to_q2.norm(), 1e-12), 1.0)) * kDegPerRad;
  if (!pair.wall_pinch &&
      (pair.width < options_.min_width_m || segment_deg > options_.max_antipodal_deg)) {
    if (options_.wall_thickness_m <= 0) {
      plan_.not_antipodal += first_pass;
      return;
    }
    pair.wall_pinch = true;
    // The fingers meet the face at the pair's midpoint, not along the segment between the two
    // points: the contacts (and the target distance) are there.
    const Eigen::Vector3d mid = 0.5 * (pair.q + pair.q2);
    pair.q = mid - 0.5 * pair.width * y;
    pair.q2 = mid + 0.5 * pair.width * y;
  }
  pair.c = 0.5 * (pair.q + pair.q2);
  pair.target_distance = DistanceToSegment(target_W_, pair.q, pair.q2);
  // Bound: no pose of this pair costs less than its most downward approach perpendicular to
  // y (asin(|y_z|) from vertical); once kKept candidates cost less, skip the pair.
  if (Bounded(pair.Cost(options_, std::asin(std::min(std::abs(y.z()), 1.0)) * kDegPerRad))) {
    ++plan_.bounded;
    return;
  }
  // The pre-shape: open just wide enough for the part and the clearance on each side.
  pair.opening = options_.pre_grasp_clearance_m > 0
                     ? std::min(g_.max_opening_m, pair.width + 2 * options_.pre_grasp_clearance_m)
                     : g_.max_opening_m;
  // 3. Approaches perpendicular to y; theta = 0 is the most downward one.
  Eigen::Vector3d e1 = -Eigen::Vector3d::UnitZ() + y * y.z();  // -z_W minus its y component
  if (e1.norm() < 1e-3) e1 = y.unitOrthogonal();
  e1.normalize();
  const Eigen::Vector3d e2 = y.cross(e1);
  for (int k = 0; k < options_.approach_samples; ++k) {
    const double theta = 2 * M_PI * k / options_.approach_samples;
    const Eigen::Vector3d z = std::cos(theta) * e1 + std::sin(theta) * e2;
    const double from_vertical_deg = std::acos(std::clamp(-z.z(), -1.0, 1.0)) * kDegPerRad;
    if (from_vertical_deg > options_.max_approach_from_vertical_deg + 1e-9) continue;
    const double cost = pair.Cost(options_, from_vertical_deg);
    if (Bounded(cost)) {
      ++plan_.bounded;
      continue;
    }
    ++plan_.candidates;
    Eigen::Matrix3d R_WG;
    R_WG.col(0) = y.cross(z);
    R_WG.col(1) = y;
    R_WG.col(2) = z;
    // G's origin (the fingertips) goes contact_depth beyond the contacts, so that they meet
    // the pads.
    const Eigen::Vector3d origin = pair.c + contact_depth * z;
    Eigen::Vector3d blocking_G = Eigen::Vector3d::Zero();
    double pad_normal_deg = 0;
    int pad_rays = 0;
    if (const char* reason =
            CheckPose(pair, R_WG, origin, &blocking_G, &pad_normal_deg, &pad_rays)) {
      Reject(reason, pair, cost, contact_depth, from_vertical_deg, blocking_G);
      continue;
    }
    // 5. Score.
    GraspCandidate candidate;
    candidate.X_WG.linear() = R_WG;
    candidate.X_WG.translation() = origin;
    candidate.contact_a_W = pair.q;
    candidate.contact_b_W = pair.q2;
    candidate.width_m = pair.width;
    candidate.opening_m = pair.opening;
    candidate.antipodal_deg = pair.antipodal_deg;
    candidate.target_distance_m = pair.target_distance;
    candidate.approach_from_vertical_deg = from_vertical_deg;
    candidate.wall_pinch = pair.wall_pinch;
    candidate.pad_normal_deg = pad_normal_deg;
    candidate.pad_rays = pad_rays;
    candidate.cost = cost;
    feasible_.push_back(candidate);
    kept_costs_.push(candidate.cost);
    if (static_cast<int>(kept_costs_.size()) > kKept) kept_costs_.pop();
  }
}

const char* CandidateSearch::CheckPose(const PairGeometry& pair, const Eigen::Matrix3d& R_WG,
                                       const Eigen::Vector3d& origin, Eigen::Vector3d* blocking_G,
                                       double* pad_normal_deg, int* pad_rays) {
  const double m = options_.collision_margin_m;
  const double half_opening = pair.opening / 2;
  const std::vector<BoxG> swept = GripperBoxes(g_, pair.opening, options_.approach_distance_m);
  // 4. Table, then the cloud.
  for (const BoxG& box : swept) {
    if (MinWorldZ(box, R_WG, origin) < options_.table_height_m + options_.table_clearance_m) {
      ++plan_.table_collisions;
      return "table";
    }
  }
  const Eigen::Matrix3d R_GW = R_WG.transpose();
  const double closing_free = pair.width / 2 + options_.contact_margin_m;
  // 4b. Pad support: how far along z_G the seen face at the seed contact (y = -width/2)
  // spans inside the pad, within the pad's width.
  double support_lo = 0, support_hi = -g_.pad_length_m;
  for (const Eigen::Vector3d& p_W : cloud_.obstacles) {
    const Eigen::Vector3d p_G = R_GW * (p_W - origin);
    // Cheap reject: beyond the fingertips or outside the gripper's extent.
    if (p_G.z() > m) continue;
    if (p_G.z() <= 0 && p_G.z() >= -g_.pad_length_m &&
        std::abs(p_G.x()) <= g_.finger_width_m / 2 &&
        std::abs(p_G.y() + pair.width / 2) <= options_.contact_margin_m) {
      support_lo = std::min(support_lo, p_G.z());
      support_hi = std::max(support_hi, p_G.z());
    }
    for (size_t b = 0; b < swept.size(); ++b) {
      if (swept[b].Contains(p_G, m)) {
        ++plan_.cloud_collisions;
        *blocking_G = p_G;
        return b + 1 < swept.size() ? "cloud: finger" : "cloud: palm";
      }
    }
    if (std::abs(p_G.x()) <= g_.finger_width_m / 2 + m && std::abs(p_G.y()) > closing_free &&
        std::abs(p_G.y()) < half_opening && p_G.z() >= -g_.finger_length_m - m) {
      ++plan_.cloud_collisions;  // in the closing sweep, outside the contacts
      *blocking_G = p_G;
      return "cloud: closing sweep";
    }
  }
  if (support_hi - support_lo < options_.min_pad_support_m) {
    ++plan_.unsupported;
    return "unsupported";
  }
  // 4c. The fingers' final volumes (their centre planes) and closing paths, seen free?
  if (!free_space_views_.empty()) {
    const double step = options_.free_space_step_m;
    int samples = 0, unobserved = 0;
    for (double side : {-1.0, 1.0}) {
      for (double yy = closing_free + step; yy <= half_opening + g_.finger_thickness_m + 1e-9;
           yy += step) {
        for (double zz = -g_.finger_length_m; zz < 0; zz += step) {
          ++samples;
          unobserved += !SeenFree(origin + R_WG * Eigen::Vector3d(0, side * yy, zz));
        }
      }
    }
    if (unobserved > options_.max_unobserved_fraction * samples) {
      ++plan_.unobserved;
      return "unobserved";
    }
  }
  // 4d. The pads' contact patches on the cloud.
  if (options_.max_pad_normal_deg < 90) {
    *pad_rays = std::numeric_limits<int>::max();
    bool slips = false;
    // The points that can reach either pad: within the ball around the pads' region
    // (|x| <= w/2 + r, -pad_length - r <= z <= r, |y| <= half the opening, in G).
    const Eigen::Vector3d pads_centre = origin - 0.5 * g_.pad_length_m * R_WG.col(2);
    const double pads_radius =
        std::sqrt(std::pow(g_.finger_width_m / 2 + options_.pad_ray_radius_m, 2) +
                  std::pow(g_.pad_length_m / 2 + options_.pad_ray_radius_m, 2) +
                  half_opening * half_opening) +
        1e-4;
    cloud_.tree.radiusSearch(pcl::PointXYZ(pads_centre.x(), pads_centre.y(), pads_centre.z()),
                             pads_radius, pad_points_, pad_squared_distances_);
    std::sort(pad_points_.begin(), pad_points_.end());
    for (double side : {1.0, -1.0}) {
      const PadContact pad = ClosePad(cloud_.points, cloud_.pad_normals(pair.target_line),
                                      pad_points_, R_GW,
                                      origin, side, half_opening, g_, options_);
      if (!pad.touched || pad.normal_deg > options_.max_pad_normal_deg) slips = true;
      *pad_normal_deg = std::max(*pad_normal_deg, pad.normal_deg);
      *pad_rays = std::min(*pad_rays, pad.rays);
    }
    if (slips) {
      ++plan_.pad_slips;
      return "pad slip";
    }
  }
  return nullptr;
}

bool CandidateSearch::SeenFree(const Eigen::Vector3d& p_W) const {
  for (const FreeSpaceView& view : free_space_views_) {
    const Eigen::Vector3d p_C = view.X_CW * p_W;
    if (p_C.z() < 0.05) continue;
    const Eigen::Vector2d uv = views_->camera.Project(p_C);
    if (!uv.allFinite() || !views_->camera.Contains(uv)) continue;
    const uint16_t d = view.depth_mm.at<uint16_t>(
        std::clamp(static_cast<int>(std::lround(uv.y())), 0, view.depth_mm.rows - 1),
        std::clamp(static_cast<int>(std::lround(uv.x())), 0, view.depth_mm.cols - 1));
    if (d > 0 && p_C.z() < d * 1e-3 - options_.free_space_margin_m) return true;
  }
  return false;
}

void CandidateSearch::Reject(const char* reason, const PairGeometry& pair, double cost,
                             double contact_depth, double from_vertical_deg,
                             const Eigen::Vector3d& blocking_G) {
  RejectedPose pose{reason,        cost,          pair.target_distance, pair.width,
                    contact_depth, from_vertical_deg, pair.wall_pinch, blocking_G};
  std::vector<RejectedPose>& kept = plan_.nearest_rejected;
  auto at = std::upper_bound(kept.begin(), kept.end(), cost,
                             [](double c, const RejectedPose& r) { return c < r.cost; });
  if (at - kept.begin() < kKeptRejected) kept.insert(at, std::move(pose));
  if (static_cast<int>(kept.size()) > kKeptRejected) kept.pop_back();
}

}  // namespace

absl::StatusOr<GraspPlan> PlanGrasp(const std::vector<Eigen::Vector3f>& cloud_W,
                                    const Eigen::Vector3d& target_W,
                                    const GraspPlannerOptions& options, const DepthViews* views) {
  if (!target_W.allFinite()) return absl::InvalidArgumentError("target point is not finite");
  if (absl::Status status = CheckOptions(options); !status.ok()) return status;
  std::vector<FreeSpaceView> free_space_views;
  if (views != nullptr && options.max_unobserved_fraction < 1) {
    for (const robot::RgbdFrame& frame : views->frames) {
      if (frame.depth_mm.type() != CV_16UC1 || frame.depth_mm.cols != views->camera.width() ||
          frame.depth_mm.rows != views->camera.height()) {
        return absl::InvalidArgumentError(absl::StrFormat(
            "a view's depth image is not CV_16UC1 of the camera's %dx%d",
            views->camera.width(), views->camera.height()));
      }
      free_space_views.push_back({frame.X_WC.inverse(), frame.depth_mm});
    }
  }
  // 1. Object points (table removed) near the target, 1a, normals; 2. seeds and contact pairs.
  PlannerCloud cloud;
  DON_RETURN_IF_ERROR(PrepareCloud(cloud_W, target_W, options, &cloud));
  DON_ASSIGN_OR_RETURN(const std::vector<int> seeds, SampleSeeds(cloud, target_W, options));
  GraspPlan plan;
  plan.approach_distance_m = options.approach_distance_m;
  std::vector<ContactPair> pairs;
  AddPointSeedPairs(cloud, seeds, options, &plan, &pairs);
  AddTargetLinePairs(cloud, seeds, target_W, options, &plan, &pairs);
  // Pairs nearest the target first, so that the bound in AddPair skips most of the rest.
  {
    std::vector<std::pair<double, size_t>> order(pairs.size());
    for (size_t i = 0; i < pairs.size(); ++i) {
      order[i] = {DistanceToSegment(target_W, pairs[i].q, pairs[i].q2), i};
    }
    std::stable_sort(order.begin(), order.end(),
                     [](const auto& a, const auto& b) { return a.first < b.first; });
    std::vector<ContactPair> sorted;
    sorted.reserve(pairs.size());
    for (const auto& [distance, i] : order) sorted.push_back(pairs[i]);
    pairs = std::move(sorted);
  }
  // 3-5. The contact depths in order; a shallower one only when nothing is feasible at the
  // deeper.
  CandidateSearch search(cloud, target_W, options, views, std::move(free_space_views), &plan);
  bool first_pass = true;
  for (double depth : options.contact_depths_m) {
    ++plan.contact_depths_tried;
    for (const ContactPair& pair : pairs) search.AddPair(pair, depth, first_pass);
    first_pass = false;
    if (!search.feasible().empty()) break;
  }
  std::vector<GraspCandidate>& feasible = search.feasible();
  const GripperGeometry& g = options.gripper;
  if (feasible.empty()) {
    return absl::NotFoundError(absl::StrFormat(
        "no feasible grasp near the target (%.3f, %.3f, %.3f): %d seeds (%d without an "
        "antipodal partner, %d wider than %.0f mm, %d not antipodal within %.0f deg) and %d "
        "wall pinches, %d gripper poses over %d contact depths (%d hit the table, %d hit the "
        "cloud, %d would go where no view saw, %d had the part under less than %.0f mm of a "
        "pad, %d would slip or close on nothing)",
        target_W.x(), target_W.y(), target_W.z(), plan.seeds, plan.no_opposite_contact,
        plan.too_wide, (g.max_opening_m - 2 * options.contact_margin_m) * 1e3, plan.not_antipodal,
        options.max_antipodal_deg, plan.wall_pinches, plan.candidates, plan.contact_depths_tried,
        plan.table_collisions, plan.cloud_collisions, plan.unobserved, plan.unsupported,
        options.min_pad_support_m * 1e3, plan.pad_slips));
  }
  std::stable_sort(
      feasible.begin(), feasible.end(),
      [](const GraspCandidate& a, const GraspCandidate& b) { return a.cost < b.cost; });
  if (static_cast<int>(feasible.size()) > CandidateSearch::kKept) {
    feasible.resize(CandidateSearch::kKept);
  }
  plan.best = feasible.front();
  plan.X_WG = plan.best.X_WG;
  plan.X_WG_pregrasp = plan.X_WG;
  plan.X_WG_pregrasp.translation() -= options.approach_distance_m * plan.X_WG.linear().col(2);
  plan.feasible = std::move(feasible);
  return plan;
}

}  // namespace don::grasp
