#include "core/geometry/camera.h"

#include <cmath>

#include "absl/status/status.h"
#include "absl/strings/str_format.h"

namespace don::geometry {

absl::StatusOr<PinholeCamera> PinholeCamera::Create(const Options& o) {
  const double values[] = {o.fx, o.fy, o.cx, o.cy, o.distortion.k1, o.distortion.k2,
                           o.distortion.p1, o.distortion.p2, o.distortion.k3};
  for (double value : values) {
    if (!std::isfinite(value)) {
      return absl::InvalidArgumentError("camera intrinsics contain a non-finite value");
    }
  }
  if (o.fx <= 0 || o.fy <= 0) {
    return absl::InvalidArgumentError(
        absl::StrFormat("focal lengths must be positive, got fx=%g fy=%g", o.fx, o.fy));
  }
  if (o.width <= 0 || o.height <= 0) {
    return absl::InvalidArgumentError(
        absl::StrFormat("image size must be positive, got %dx%d", o.width, o.height));
  }
  return PinholeCamera(o);
}

PinholeCamera PinholeCamera::Carmine() {
  Options o;
  o.fx = o.fy = 533.0;
  o.width = 640;
  o.height = 480;
  o.cx = 319.5;
  o.cy = 239.5;
  return PinholeCamera(o);
}

Eigen::Matrix3d PinholeCamera::K() const {
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  K(0, 0) = fx();
  K(1, 1) = fy();
  K(0, 2) = cx();
  K(1, 2) = cy();
  return K;
}

Eigen::Vector2d PinholeCamera::Distort(const Eigen::Vector2d& xy) const {
  const Distortion& d = options_.distortion;
  const double x = xy.x(), y = xy.y();
  const double r2 = x * x + y * y;
  const double radial = 1 + r2 * (d.k1 + r2 * (d.k2 + r2 * d.k3));
  return {x * radial + 2 * d.p1 * x * y + d.p2 * (r2 + 2 * x * x),
          y * radial + d.p1 * (r2 + 2 * y * y) + 2 * d.p2 * x * y};
}

Eigen::Vector2d PinholeCamera::Undistort(const Eigen::Vector2d& xy_distorted) const {
  // Fixed-point iteration x <- (x_d - tangential(x)) / radial(x), as cv::undistortPoints does.
  const Distortion& d = options_.distortion;
  Eigen::Vector2d xy = xy_distorted;
  for (int iteration = 0; iteration < 20; ++iteration) {
    const double x = xy.x(), y = xy.y();
    const double r2 = x * x + y * y;
    const double radial = 1 + r2 * (d.k1 + r2 * (d.k2 + r2 * d.k3));
    const double dx = 2 * d.p1 * x * y + d.p2 * (r2 + 2 * x * x);
    const double dy = d.p1 * (r2 + 2 * y * y) + 2 * d.p2 * x * y;
    const Eigen::Vector2d next((xy_distorted.x() - dx) / radial,
                               (xy_distorted.y() - dy) / radial);
    if ((next - xy).squaredNorm() < 1e-24) return next;
    xy = next;
  }
  return xy;
}

Eigen::Vector2d PinholeCamera::Project(const Eigen::Vector3d& p_CQ) const {
  Eigen::Vector2d xy(p_CQ.x() / p_CQ.z(), p_CQ.y() / p_CQ.z());
  if (!options_.distortion.IsZero()) xy = Distort(xy);
  return {fx() * xy.x() + cx(), fy() * xy.y() + cy()};
}

Eigen::Vector3d PinholeCamera::Ray(const Eigen::Vector2d& uv) const {
  Eigen::Vector2d xy((uv.x() - cx()) / fx(), (uv.y() - cy()) / fy());
  if (!options_.distortion.IsZero()) xy = Undistort(xy);
  return {xy.x(), xy.y(), 1.0};
}

Eigen::Vector3d PinholeCamera::BackProject(const Eigen::Vector2d& uv, double depth_m) const {
  return Ray(uv) * depth_m;
}

PinholeCamera PinholeCamera::Scaled(double scale) const {
  Options o = options_;
  o.fx *= scale;
  o.fy *= scale;
  o.cx = (o.cx + 0.5) * scale - 0.5;
  o.cy = (o.cy + 0.5) * scale - 0.5;
  o.width = static_cast<int>(std::lround(o.width * scale));
  o.height = static_cast<int>(std::lround(o.height * scale));
  return PinholeCamera(o);
}

std::string PinholeCamera::DebugString() const {
  return absl::StrFormat("PinholeCamera(%dx%d fx=%.3f fy=%.3f cx=%.3f cy=%.3f)", width(),
                         height(), fx(), fy(), cx(), cy());
}

}  // namespace don::geometry
