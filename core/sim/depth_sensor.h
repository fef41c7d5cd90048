#pragma once
// Depth-noise model of a Primesense Carmine / Kinect-v1-like structured-light sensor.
//
// What it is for: turns the renderer's ideal depth (RenderOutput::depth_m, z in C, metres) into
// what the real sensor writes to the DON dataset's NNNNNN_depth.png: CV_16UC1 depth in
// millimetres, 0 = no measurement.
//
// Model, applied per pixel (u, v) in this order (each step documented on its option):
//   1. lateral noise (off by default): the pixel reads the depth of a neighbour displaced by
//      round(N(0, lateral_sigma_px)) in u and v;
//   2. range limits: ideal depth outside [min_depth_m, max_depth_m] (or 0 = nothing hit) -> 0;
//   3. dropouts (each an independent Bernoulli draw):
//      - grazing angle: theta = angle between the surface normal and the viewing ray; the
//        dropout probability ramps linearly from 0 at grazing_start_rad to 1 at grazing_full_rad;
//      - depth discontinuities: a pixel whose 3x3 neighbourhood of valid ideal depths spans more
//        than edge_depth_jump_m is dropped with edge_dropout_probability;
//      - speckle: any pixel is dropped with speckle_dropout_probability;
//   4. axial noise, z += N(0, sigma_z) with (Nguyen, Izadi & Lovell, "Modeling Kinect Sensor
//      Noise for Improved 3D Reconstruction and Tracking", 3DIMPVT 2012, axial-noise fit):
//        sigma_z(z, theta) = 0.0012 + 0.0019 (z - 0.4)^2 + 0.0001 / sqrt(z) * theta^2 / (pi/2 -
//        theta)^2
//      (metres; the paper adds the angle term for theta > 60 deg only; below that it is < 0.1 mm,
//      so it is applied everywhere here to keep sigma continuous, except that theta < 15 deg
//      counts as 0, where the term is < 0.004 mm);
//   5. optional disparity quantisation (off by default): the structured-light sensor measures
//      disparity d = f b / z in steps of disparity_step_px; z -> f b / (round(d / step) step);
//   6. quantisation to whole millimetres (round to nearest), values clamped to [1, 65535].
// The noiseless mode skips 1, 3, 4 and 5: it applies the range limits and the millimetre
// quantisation only (set min_depth_m = 0 and a large max_depth_m to disable the limits too).
//
// Not modelled: the projector's occlusion shadow beside objects (the IR projector sits 7.5 cm
// from the IR camera), IR-absorbing / specular materials, temporal correlation.
//
// Determinism: the output is a function of the inputs and the generator state: Measure() draws
// one seed per band of 16 rows from `rng` (advancing it by 30 draws for 480 rows) and each band
// runs its own std::mt19937, so results do not depend on Options::num_threads.
// Thread-safe: const methods only; concurrent callers must not share a generator.

#include <cstdint>
#include <random>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/geometry/camera.h"
#include "core/sim/renderer.h"
#include "opencv2/core.hpp"

namespace don::sim {

class DepthSensor {
 public:
  struct Options {
    /// Only range limits and millimetre quantisation (no noise, no dropouts).
    bool noiseless = false;

    /// Valid ideal depth range, metres (Carmine 1.08: about 0.35-3.5 m). Outside -> 0.
    double min_depth_m = 0.35;
    double max_depth_m = 3.5;

    /// Axial noise sigma_z = base + quadratic (z - reference)^2 + angle / sqrt(z) *
    /// theta^2 / (pi/2 - theta)^2, metres (Nguyen et al. 2012). Set all to 0 to disable.
    double axial_sigma_base_m = 0.0012;
    double axial_sigma_quadratic_per_m = 0.0019;  ///< metres per metre^2
    double axial_sigma_reference_depth_m = 0.4;
    double axial_sigma_angle_m = 0.0001;  ///< metres * sqrt(metres)

    /// Lateral noise, pixels (0 = off). Nguyen et al. measured about 0.8 px for a Kinect.
    double lateral_sigma_px = 0.0;

    /// Grazing-angle dropout ramp, radians: probability 0 below start, 1 above full.
    double grazing_start_rad = 1.2217;  ///< 70 degrees
    double grazing_full_rad = 1.4835;   ///< 85 degrees

    /// Dropout near depth discontinuities: 3x3 range of valid ideal depths above the jump.
    double edge_depth_jump_m = 0.02;
    double edge_dropout_probability = 0.5;

    /// Independent random dropout of any pixel.
    double speckle_dropout_probability = 0.002;

    /// Disparity quantisation (structured light): off when disparity_step_px = 0. The focal
    /// length is the camera's fx; Carmine / Kinect v1: baseline 0.075 m, 1/8 px steps.
    double disparity_step_px = 0.0;
    double baseline_m = 0.075;

    /// Threads per Measure() call; 0 = std::thread::hardware_concurrency(). The result does not
    /// depend on it.
    int num_threads = 0;
  };

  /// INVALID_ARGUMENT for inconsistent options (negative sigmas, probabilities outside [0, 1],
  /// min_depth_m > max_depth_m, grazing_start_rad > grazing_full_rad, ...), quoting the values.
  static absl::StatusOr<DepthSensor> Create(const Options& options);

  /// Simulated measurement of `render` (uses depth_m and normal_C) seen by `camera`.
  /// Returns CV_16UC1 depth in millimetres, 0 = invalid. INVALID_ARGUMENT when the images are
  /// missing, of the wrong type, or not camera-sized, or `rng` is null.
  absl::StatusOr<cv::Mat> Measure(const RenderOutput& render, const geometry::PinholeCamera& camera,
                                  std::mt19937* rng) const;
  /// The same with a generator seeded by `seed`.
  absl::StatusOr<cv::Mat> Measure(const RenderOutput& render, const geometry::PinholeCamera& camera,
                                  uint32_t seed) const;
  /// The same from the two images: depth_m CV_32FC1 (z in C, metres, 0 = nothing) and
  /// normal_C CV_32FC3 (unit normals in C; a zero normal is treated as facing the camera).
  absl::StatusOr<cv::Mat> Measure(const cv::Mat& depth_m, const cv::Mat& normal_C,
                                  const geometry::PinholeCamera& camera, std::mt19937* rng) const;

  /// sigma_z(z, theta) of the axial noise in metres (theta in radians, clamped below pi/2).
  double AxialSigma(double depth_m, double theta_rad) const;

  const Options& options() const { return options_; }

 private:
  explicit DepthSensor(const Options& options) : options_(options) {}
  Options options_;
};

}  // namespace don::sim
