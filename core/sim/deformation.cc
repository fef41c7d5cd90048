#include "core/sim/deformation.h"

#include <cmath>

#include "absl/strings/str_format.h"

namespace don::sim {

std::string Deformation::DebugString() const {
  return absl::StrFormat("squash=%.3f twist=%.1fdeg bend=%.2f/m", squash,
                         twist_rad * 180.0 / M_PI, bend_curvature_per_m);
}

Deformation Deformation::Random(double strength, double object_length_m, std::mt19937* rng) {
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  Deformation d;
  d.squash = 1.0 - strength * 0.25 * std::abs(unit(*rng));
  d.twist_rad = strength * (35.0 * M_PI / 180.0) * unit(*rng);
  const double bend_angle = strength * (50.0 * M_PI / 180.0) * unit(*rng);
  d.bend_curvature_per_m = object_length_m > 1e-6 ? bend_angle / object_length_m : 0.0;
  return d;
}

std::vector<Eigen::Vector3f> Deform(const std::vector<Eigen::Vector3f>& rest_vertices,
                                    const Eigen::AlignedBox3f& rest_bounds,
                                    const Deformation& d) {
  if (d.IsIdentity()) return rest_vertices;
  const Eigen::Vector3f size = rest_bounds.sizes();
  const double height = std::max(1e-6f, size.z());
  // Long horizontal axis: x or y, whichever is longer.
  const bool long_is_x = size.x() >= size.y();
  const double inv_sqrt_squash = 1.0 / std::sqrt(d.squash);
  const double k = d.bend_curvature_per_m;
  std::vector<Eigen::Vector3f> out(rest_vertices.size());
  for (size_t i = 0; i < rest_vertices.size(); ++i) {
    double x = rest_vertices[i].x(), y = rest_vertices[i].y(), z = rest_vertices[i].z();
    // Squash.
    x *= inv_sqrt_squash;
    y *= inv_sqrt_squash;
    const double rest_z = z;
    z *= d.squash;
    // Twist (angle from the rest height, so it is independent of the squash).
    const double angle = d.twist_rad * rest_z / height;
    const double c = std::cos(angle), s = std::sin(angle);
    const double xt = c * x - s * y, yt = s * x + c * y;
    x = xt;
    y = yt;
    // Bend in the table plane.
    if (k != 0.0) {
      double t = long_is_x ? x : y;
      double n = long_is_x ? y : -x;  // (t, n) right-handed in the plane
      const double R = 1.0 / k;
      const double theta = t * k;
      const double t_new = (R - n) * std::sin(theta);
      const double n_new = R - (R - n) * std::cos(theta);
      if (long_is_x) {
        x = t_new;
        y = n_new;
      } else {
        y = t_new;
        x = -n_new;
      }
    }
    out[i] = Eigen::Vector3f(x, y, z);
  }
  return out;
}

}  // namespace don::sim
