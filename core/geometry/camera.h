#pragma once
// Pinhole camera with optional plumb-bob (Brown-Conrady) distortion.
//
// Frames and units: the camera frame C is OpenCV's (x right, y down, z forward), in metres.
// Pixels are (u, v) with u to the right and v down; pixel centres sit at integer coordinates,
// so the pixel in column c and row r covers [c - 0.5, c + 0.5) x [r - 0.5, r + 0.5).
// Depth means the z coordinate in C (not the ray length), as in the DON dataset's depth PNGs.
//
// Distortion (OpenCV / ROS "plumb_bob", coefficients k1, k2, p1, p2, k3) maps normalised
// coordinates (x, y) = (X/Z, Y/Z) to
//   x' = x (1 + k1 r^2 + k2 r^4 + k3 r^6) + 2 p1 x y + p2 (r^2 + 2 x^2)
//   y' = y (1 + k1 r^2 + k2 r^4 + k3 r^6) + p1 (r^2 + 2 y^2) + 2 p2 x y
// and then u = fx x' + cx, v = fy y' + cy. Back-projection inverts the distortion by fixed-point
// iteration. Thread-safe: the class is immutable.

#include <array>
#include <string>

#include "Eigen/Core"
#include "absl/status/statusor.h"

namespace don::geometry {

/// Plumb-bob distortion coefficients, OpenCV order (k1, k2, p1, p2, k3).
struct Distortion {
  double k1 = 0, k2 = 0, p1 = 0, p2 = 0, k3 = 0;
  bool IsZero() const { return k1 == 0 && k2 == 0 && p1 == 0 && p2 == 0 && k3 == 0; }
  std::array<double, 5> AsArray() const { return {k1, k2, p1, p2, k3}; }
};

class PinholeCamera {
 public:
  struct Options {
    double fx = 0, fy = 0;  ///< focal lengths in pixels, > 0
    double cx = 0, cy = 0;  ///< principal point in pixels
    int width = 0, height = 0;  ///< image size in pixels, > 0
    Distortion distortion;
  };

  /// Validates the options (positive focal lengths and image size, finite values).
  static absl::StatusOr<PinholeCamera> Create(const Options& options);

  /// The default simulated Primesense Carmine: 640x480, fx = fy = 533, centred, no distortion.
  static PinholeCamera Carmine();

  double fx() const { return options_.fx; }
  double fy() const { return options_.fy; }
  double cx() const { return options_.cx; }
  double cy() const { return options_.cy; }
  int width() const { return options_.width; }
  int height() const { return options_.height; }
  const Distortion& distortion() const { return options_.distortion; }
  const Options& options() const { return options_; }
  /// The 3x3 intrinsic matrix K.
  Eigen::Matrix3d K() const;

  /// Projects p_CQ (metres, z > 0 required; checked by the caller) to a pixel (u, v).
  Eigen::Vector2d Project(const Eigen::Vector3d& p_CQ) const;

  /// The point p_CQ at depth `depth_m` (z in C) seen at pixel (u, v).
  Eigen::Vector3d BackProject(const Eigen::Vector2d& uv, double depth_m) const;

  /// Normalised undistorted ray direction (x, y, 1) for pixel (u, v).
  Eigen::Vector3d Ray(const Eigen::Vector2d& uv) const;

  /// Whether (u, v) lies inside the image (within half a pixel of the border pixels' centres).
  bool Contains(const Eigen::Vector2d& uv) const {
    return uv.x() >= -0.5 && uv.y() >= -0.5 && uv.x() < width() - 0.5 &&
           uv.y() < height() - 0.5;
  }

  /// The same camera for an image resized by `scale` (e.g. 0.5 for 640x480 -> 320x240), with
  /// pixel-centre-correct principal point: c' = (c + 0.5) * scale - 0.5.
  PinholeCamera Scaled(double scale) const;

  std::string DebugString() const;

 private:
  explicit PinholeCamera(const Options& options) : options_(options) {}
  Eigen::Vector2d Distort(const Eigen::Vector2d& xy) const;
  Eigen::Vector2d Undistort(const Eigen::Vector2d& xy_distorted) const;

  Options options_;
};

}  // namespace don::geometry
