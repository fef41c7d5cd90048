#pragma once
// A wrist-camera scan like the paper's robot (appendix A): ~70 s at 30 Hz with the camera
// gazing at the workspace from varied heights, azimuths, distances and roll.
//
// The camera centre moves on a smooth path around the target: the azimuth sweeps back and
// forth over `azimuth_sweep_rad` (centred on the side facing the robot base) while the elevation,
// distance and roll oscillate at incommensurate rates, so the passes cross at different heights.
// All poses are X_WC (OpenCV camera frame), gazing at the target plus a small slowly varying
// offset.

#include <cstdint>
#include <random>
#include <vector>

#include "Eigen/Core"
#include "core/geometry/rigid_transform.h"

namespace don::robot {

struct ScanTrajectoryOptions {
  double duration_s = 70.0;
  double rate_hz = 30.0;
  Eigen::Vector3d target_W = Eigen::Vector3d(0.6, 0.0, 0.0);  ///< point the camera gazes at
  double min_distance_m = 0.45, max_distance_m = 0.8;          ///< camera to target
  double min_elevation_rad = 0.55, max_elevation_rad = 1.25;   ///< above the table plane
  double azimuth_sweep_rad = 5.0;   ///< total azimuth range covered (~290 degrees)
  int sweeps = 6;                   ///< back-and-forth passes over the azimuth range
  double max_roll_rad = 0.5;        ///< camera roll about its optical axis
  double gaze_jitter_m = 0.04;      ///< amplitude of the gaze-point wander
};

struct TimedPose {
  geometry::RigidTransform X_WC;
  int64_t timestamp_ns = 0;
};

/// The scan's poses at `rate_hz`. Randomness (phases, start azimuth) comes from `rng`.
std::vector<TimedPose> MakeScanTrajectory(const ScanTrajectoryOptions& options, std::mt19937* rng);

}  // namespace don::robot
