#include "core/sim/depth_sensor.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <functional>
#include <limits>
#include <thread>
#include <vector>

#include "absl/strings/str_format.h"
#include "opencv2/imgproc.hpp"

namespace don::sim {
namespace {

// Rows per band of the parallel loop (each band has its own generator).
constexpr int kBandRows = 16;
constexpr double kHalfPi = 1.5707963267948966;
// cos(15 deg): below 15 degrees theta^2 / (pi/2 - theta)^2 < 0.04, i.e. < 0.004 mm of sigma_z.
constexpr double kAngleTermNegligibleCos = 0.96592582628906831;

bool IsProbability(double p) { return p >= 0.0 && p <= 1.0; }
bool IsNonNegative(double x) { return x >= 0.0 && std::isfinite(x); }

// The 3x3 minimum and maximum of the valid (finite, > 0) depths around each pixel.
void NeighbourhoodDepthRange(const cv::Mat& depth_m, cv::Mat* minimum, cv::Mat* maximum) {
  cv::Mat for_min(depth_m.size(), CV_32FC1), for_max(depth_m.size(), CV_32FC1);
  for (int v = 0; v < depth_m.rows; ++v) {
    const float* z_row = depth_m.ptr<float>(v);
    float* min_row = for_min.ptr<float>(v);
    float* max_row = for_max.ptr<float>(v);
    for (int u = 0; u < depth_m.cols; ++u) {
      const bool valid = std::isfinite(z_row[u]) && z_row[u] > 0.f;
      min_row[u] = valid ? z_row[u] : std::numeric_limits<float>::max();
      max_row[u] = valid ? z_row[u] : 0.f;
    }
  }
  cv::erode(for_min, *minimum, cv::Mat());   // 3x3 minimum
  cv::dilate(for_max, *maximum, cv::Mat());  // 3x3 maximum
}

// Runs process_band(0 .. num_bands-1) on `requested_threads` threads (0: one per core), each
// taking the next band not yet taken.
void RunBands(int num_bands, int requested_threads, const std::function<void(int)>& process_band) {
  std::atomic<int> next_band{0};
  auto worker = [&] {
    for (int band = next_band++; band < num_bands; band = next_band++) process_band(band);
  };
  const int num_threads = std::min(
      num_bands, requested_threads > 0
                     ? requested_threads
                     : std::max(1, static_cast<int>(std::thread::hardware_concurrency())));
  std::vector<std::thread> threads;
  for (int i = 1; i < num_threads; ++i) threads.emplace_back(worker);
  worker();
  for (std::thread& thread : threads) thread.join();
}

}  // namespace

absl::StatusOr<DepthSensor> DepthSensor::Create(const Options& o) {
  if (!IsNonNegative(o.min_depth_m) || !(o.max_depth_m > o.min_depth_m) ||
      !std::isfinite(o.max_depth_m)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "depth range [%g, %g] m must satisfy 0 <= min < max < inf", o.min_depth_m, o.max_depth_m));
  }
  if (o.max_depth_m > 65.535) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "max_depth_m %g does not fit 16-bit millimetres (<= 65.535 m)", o.max_depth_m));
  }
  if (!IsNonNegative(o.axial_sigma_base_m) || !IsNonNegative(o.axial_sigma_quadratic_per_m) ||
      !IsNonNegative(o.axial_sigma_angle_m) || !std::isfinite(o.axial_sigma_reference_depth_m)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "axial noise coefficients (%g, %g, %g, reference %g) must be finite and >= 0",
        o.axial_sigma_base_m, o.axial_sigma_quadratic_per_m, o.axial_sigma_angle_m,
        o.axial_sigma_reference_depth_m));
  }
  if (!IsNonNegative(o.lateral_sigma_px)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("lateral_sigma_px %g must be finite and >= 0", o.lateral_sigma_px));
  }
  if (!(o.grazing_start_rad >= 0) || !(o.grazing_full_rad > o.grazing_start_rad) ||
      o.grazing_full_rad > kHalfPi) {
    return absl::InvalidArgumentError(
        absl::StrFormat("grazing ramp [%g, %g] rad must satisfy 0 <= start < full <= pi/2",
                        o.grazing_start_rad, o.grazing_full_rad));
  }
  if (!IsNonNegative(o.edge_depth_jump_m) || !IsProbability(o.edge_dropout_probability) ||
      !IsProbability(o.speckle_dropout_probability)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "edge jump %g m must be >= 0 and probabilities (edge %g, speckle %g) in [0, 1]",
        o.edge_depth_jump_m, o.edge_dropout_probability, o.speckle_dropout_probability));
  }
  if (o.num_threads < 0) {
    return absl::InvalidArgumentError(absl::StrFormat("num_threads %d is negative", o.num_threads));
  }
  if (!IsNonNegative(o.disparity_step_px) || !(o.baseline_m > 0) || !std::isfinite(o.baseline_m)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("disparity step %g px must be >= 0 and baseline %g m > 0",
                        o.disparity_step_px, o.baseline_m));
  }
  return DepthSensor(o);
}

double DepthSensor::AxialSigma(double depth_m, double theta_rad) const {
  const Options& o = options_;
  const double dz = depth_m - o.axial_sigma_reference_depth_m;
  // Keep the angle term finite at exactly grazing incidence.
  const double theta = std::clamp(theta_rad, 0.0, kHalfPi - 1e-3);
  const double angle_ratio = theta / (kHalfPi - theta);
  return o.axial_sigma_base_m + o.axial_sigma_quadratic_per_m * dz * dz +
         o.axial_sigma_angle_m / std::sqrt(std::max(depth_m, 1e-6)) * angle_ratio * angle_ratio;
}

absl::StatusOr<cv::Mat> DepthSensor::Measure(const RenderOutput& render,
                                             const geometry::PinholeCamera& camera,
                                             std::mt19937* rng) const {
  return Measure(render.depth_m, render.normal_C, camera, rng);
}

absl::StatusOr<cv::Mat> DepthSensor::Measure(const RenderOutput& render,
                                             const geometry::PinholeCamera& camera,
                                             uint32_t seed) const {
  std::mt19937 rng(seed);
  return Measure(render.depth_m, render.normal_C, camera, &rng);
}

absl::StatusOr<cv::Mat> DepthSensor::Measure(const cv::Mat& depth_m, const cv::Mat& normal_C,
                                             const geometry::PinholeCamera& camera,
                                             std::mt19937* rng) const {
  const int width = camera.width(), height = camera.height();
  if (depth_m.type() != CV_32FC1 || depth_m.cols != width || depth_m.rows != height) {
    return absl::InvalidArgumentError(
        absl::StrFormat("depth_m is %dx%d of type %d, expected %dx%d CV_32FC1", depth_m.cols,
                        depth_m.rows, depth_m.type(), width, height));
  }
  if (normal_C.type() != CV_32FC3 || normal_C.cols != width || normal_C.rows != height) {
    return absl::InvalidArgumentError(
        absl::StrFormat("normal_C is %dx%d of type %d, expected %dx%d CV_32FC3", normal_C.cols,
                        normal_C.rows, normal_C.type(), width, height));
  }
  if (rng == nullptr) return absl::InvalidArgumentError("null random generator");

  const Options& o = options_;
  cv::Mat out(height, width, CV_16UC1, cv::Scalar(0));
  auto in_range = [&](float z) {
    return std::isfinite(z) && z > 0.f && z >= o.min_depth_m && z <= o.max_depth_m;
  };
  auto to_mm = [](double z) -> uint16_t {
    const long mm = std::lround(z * 1000.0);
    return static_cast<uint16_t>(std::clamp(mm, 1L, 65535L));
  };

  if (o.noiseless) {
    for (int v = 0; v < height; ++v) {
      const float* z_row = depth_m.ptr<float>(v);
      uint16_t* out_row = out.ptr<uint16_t>(v);
      for (int u = 0; u < width; ++u) {
        if (in_range(z_row[u])) out_row[u] = to_mm(z_row[u]);
      }
    }
    return out;
  }

  const double grazing_span = o.grazing_full_rad - o.grazing_start_rad;
  const double cos_grazing_start = std::cos(o.grazing_start_rad);
  const double cos_theta_needed = std::max(kAngleTermNegligibleCos, cos_grazing_start);
  const bool lateral = o.lateral_sigma_px > 0;
  const bool edges = o.edge_dropout_probability > 0;
  const bool distorted = !camera.distortion().IsZero();
  const double focal_px = camera.fx();

  // Undistorted normalised ray coordinates per column and row.
  std::vector<double> ray_x(width), ray_y(height);
  for (int u = 0; u < width; ++u) ray_x[u] = (u - camera.cx()) / camera.fx();
  for (int v = 0; v < height; ++v) ray_y[v] = (v - camera.cy()) / camera.fy();

  // 3x3 minimum and maximum of the valid ideal depths, for the discontinuity test.
  cv::Mat neighbourhood_min, neighbourhood_max;
  if (edges) NeighbourhoodDepthRange(depth_m, &neighbourhood_min, &neighbourhood_max);

  // Rows are processed in bands of kBandRows, each with its own generator seeded from `rng` in
  // band order, so the result does not depend on the number of threads.
  const int num_bands = (height + kBandRows - 1) / kBandRows;
  std::vector<uint32_t> band_seeds(num_bands);
  for (uint32_t& seed : band_seeds) seed = (*rng)();

  auto process_band = [&](int band) {
    std::mt19937 band_rng(band_seeds[band]);
    // Bernoulli(p) compares one 32-bit draw with p * 2^32; Gaussians are float (one 32-bit
    // draw per uniform in the polar method).
    auto bernoulli = [&band_rng](double p) {
      return static_cast<double>(band_rng()) < p * 4294967296.0;
    };
    std::normal_distribution<float> normal(0.f, 1.f);
    const int v_end = std::min(height, (band + 1) * kBandRows);
    for (int v = band * kBandRows; v < v_end; ++v) {
      uint16_t* out_row = out.ptr<uint16_t>(v);
      for (int u = 0; u < width; ++u) {
        // 1. Lateral noise: read a displaced pixel.
        int su = u, sv = v;
        if (lateral) {
          su = std::clamp(u + static_cast<int>(std::lround(o.lateral_sigma_px * normal(band_rng))),
                          0, width - 1);
          sv = std::clamp(v + static_cast<int>(std::lround(o.lateral_sigma_px * normal(band_rng))),
                          0, height - 1);
        }
        const float z = depth_m.at<float>(sv, su);
        // 2. Range.
        if (!in_range(z)) continue;
        // 3a. Speckle.
        if (o.speckle_dropout_probability > 0 && bernoulli(o.speckle_dropout_probability)) continue;
        // 3b. Grazing angle theta between the normal and the viewing ray.
        const cv::Vec3f& n = normal_C.at<cv::Vec3f>(sv, su);
        const double n_norm =
            std::sqrt(double(n[0]) * n[0] + double(n[1]) * n[1] + double(n[2]) * n[2]);
        double cos_theta = 1.0;
        if (n_norm > 0) {
          Eigen::Vector3d ray_C = distorted ? camera.Ray(Eigen::Vector2d(su, sv))
                                            : Eigen::Vector3d(ray_x[su], ray_y[sv], 1.0);
          cos_theta = std::min(
              1.0, std::abs(n[0] * ray_C.x() + n[1] * ray_C.y() + n[2]) / (n_norm * ray_C.norm()));
        }
        // Below 15 degrees the angle term of sigma_z is negligible: skip the acos there.
        const double theta = cos_theta < cos_theta_needed ? std::acos(cos_theta) : 0.0;
        if (cos_theta < cos_grazing_start) {
          const double p = std::min(1.0, (theta - o.grazing_start_rad) / grazing_span);
          if (p >= 1.0 || bernoulli(p)) continue;
        }
        // 3c. Depth discontinuity in the 3x3 neighbourhood of valid ideal depths.
        if (edges && neighbourhood_max.at<float>(sv, su) - neighbourhood_min.at<float>(sv, su) >
                         o.edge_depth_jump_m) {
          if (o.edge_dropout_probability >= 1.0 || bernoulli(o.edge_dropout_probability)) continue;
        }
        // 4. Axial noise.
        double z_noisy = z + AxialSigma(z, theta) * normal(band_rng);
        // 5. Disparity quantisation.
        if (o.disparity_step_px > 0 && z_noisy > 0) {
          const double fb = focal_px * o.baseline_m;
          const double disparity =
              std::round(fb / z_noisy / o.disparity_step_px) * o.disparity_step_px;
          if (disparity <= 0) continue;
          z_noisy = fb / disparity;
        }
        if (!(z_noisy > 0)) continue;
        // 6. Millimetres.
        out_row[u] = to_mm(z_noisy);
      }
    }
  };

  RunBands(num_bands, o.num_threads, process_band);
  return out;
}

}  // namespace don::sim
