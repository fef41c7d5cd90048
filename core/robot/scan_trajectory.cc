#include "core/robot/scan_trajectory.h"

#include <cmath>

namespace don::robot {

std::vector<TimedPose> MakeScanTrajectory(const ScanTrajectoryOptions& o, std::mt19937* rng) {
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const int count = std::max(1, static_cast<int>(std::lround(o.duration_s * o.rate_hz)));
  // The robot base is at the origin of W: centre the azimuth sweep on the side facing it.
  const double facing_base = std::atan2(-o.target_W.y(), -o.target_W.x());
  const double phase_elevation = 2 * M_PI * unit(*rng);
  const double phase_distance = 2 * M_PI * unit(*rng);
  const double phase_roll = 2 * M_PI * unit(*rng);
  const double phase_gaze = 2 * M_PI * unit(*rng);
  const double direction = unit(*rng) < 0.5 ? 1.0 : -1.0;
  std::vector<TimedPose> poses;
  poses.reserve(count);
  const int64_t start_ns = 1'700'000'000'000'000'000LL;
  for (int i = 0; i < count; ++i) {
    const double s = static_cast<double>(i) / std::max(1, count - 1);  // 0..1
    // Triangle wave for the back-and-forth sweeps, smoothed at the turns with a cosine.
    const double sweep_phase = s * o.sweeps;
    const double azimuth_unit = 0.5 - 0.5 * std::cos(M_PI * sweep_phase);  // 0..1..0..
    const double azimuth =
        facing_base + direction * (azimuth_unit - 0.5) * o.azimuth_sweep_rad;
    const double elevation_unit = 0.5 + 0.5 * std::sin(2 * M_PI * 3.3 * s + phase_elevation);
    const double elevation =
        o.min_elevation_rad + (o.max_elevation_rad - o.min_elevation_rad) * elevation_unit;
    const double distance_unit = 0.5 + 0.5 * std::sin(2 * M_PI * 4.7 * s + phase_distance);
    const double distance =
        o.min_distance_m + (o.max_distance_m - o.min_distance_m) * distance_unit;
    const double roll = o.max_roll_rad * std::sin(2 * M_PI * 10.3 * s + phase_roll);
    const Eigen::Vector3d gaze_W =
        o.target_W + o.gaze_jitter_m * Eigen::Vector3d(std::sin(2 * M_PI * 1.9 * s + phase_gaze),
                                                       std::cos(2 * M_PI * 2.7 * s + phase_gaze),
                                                       0.0);
    const Eigen::Vector3d p_WCamera =
        o.target_W + distance * Eigen::Vector3d(std::cos(elevation) * std::cos(azimuth),
                                                std::cos(elevation) * std::sin(azimuth),
                                                std::sin(elevation));
    TimedPose pose;
    pose.X_WC = geometry::LookAt(p_WCamera, gaze_W, Eigen::Vector3d::UnitZ(), roll);
    pose.timestamp_ns = start_ns + static_cast<int64_t>(std::llround(i * 1e9 / o.rate_hz));
    poses.push_back(pose);
  }
  return poses;
}

}  // namespace don::robot
