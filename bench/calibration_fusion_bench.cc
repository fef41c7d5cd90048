// Hand-eye calibration against reconstruction quality: a simulated wrist camera mounted off its
// nominal extrinsics scans one arrangement through the nominal X_EC and again after a
// robot-driven calibration, and the depth rendered from each reconstruction is compared with
// the simulator's true depth on object pixels (tests/calib/calibration_fusion_eval.h).
//
//   calibration_fusion_bench [--out DIR] [--camera-scale 1] [--mount-error-mm 8]
//       [--mount-error-deg 1.5] [--mount-seed 1] [--objects mug,...] [--duration-s 20]
//       [--voxel-mm 3] [--views 16] [--seed 1] [--stride 1]
//
// --out keeps the two scenes (DIR/nominal, DIR/calibrated; DIR must not hold them yet); without
// it they go to a temporary folder that is removed. Ends with
//   RESULT nominal_median_mm=... nominal_p95_mm=... calibrated_median_mm=...
//          calibrated_p95_mm=... ...

#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <functional>
#include <map>
#include <string>

#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "tests/calib/calibration_fusion_eval.h"

int main(int argc, char** argv) {
  namespace fs = std::filesystem;
  don::calib::testing::FusionComparisonOptions options;
  std::string out;
  using Setter = std::function<void(const char*)>;
  const std::map<std::string, Setter> setters = {
      {"--out", [&](const char* v) { out = v; }},
      {"--camera-scale", [&](const char* v) { options.camera_scale = std::atof(v); }},
      {"--mount-error-mm", [&](const char* v) { options.mount_error_mm = std::atof(v); }},
      {"--mount-error-deg", [&](const char* v) { options.mount_error_deg = std::atof(v); }},
      {"--mount-seed", [&](const char* v) { options.mount_seed = std::atoi(v); }},
      {"--objects", [&](const char* v) { options.objects = absl::StrSplit(v, ','); }},
      {"--duration-s", [&](const char* v) { options.scan_duration_s = std::atof(v); }},
      {"--voxel-mm", [&](const char* v) { options.voxel_size_mm = std::atof(v); }},
      {"--views", [&](const char* v) { options.views = std::atoi(v); }},
      {"--seed", [&](const char* v) { options.seed = std::atoi(v); }},
      {"--stride", [&](const char* v) { options.eval_stride = std::max(1, std::atoi(v)); }},
  };
  for (int i = 1; i < argc; i += 2) {
    const auto setter = setters.find(argv[i]);
    if (setter == setters.end() || i + 1 >= argc) {
      std::fprintf(stderr, "calibration_fusion_bench: unknown flag or missing value: %s\n",
                   argv[i]);
      return 2;
    }
    setter->second(argv[i + 1]);
  }
  const bool keep = !out.empty();
  if (!keep) {
    out = (fs::temp_directory_path() / ("calibration_fusion_bench_" + std::to_string(getpid())))
              .string();
  }
  auto comparison = don::calib::testing::CompareFusionWithCalibration(out, options);
  if (!keep) fs::remove_all(out);
  if (!comparison.ok()) {
    std::fprintf(stderr, "calibration_fusion_bench: %s\n", comparison.status().ToString().c_str());
    return 1;
  }
  const auto& c = *comparison;
  const auto& r = c.calibration;
  std::printf(
      "camera %.0f%% of 640x480, mount off by %.2f deg %.1f mm; %s, %.0f s scans, "
      "voxel %.1f mm\n",
      100 * options.camera_scale, c.nominal_rotation_error_deg, c.nominal_translation_error_mm,
      absl::StrJoin(options.objects, ",").c_str(), options.scan_duration_s, options.voxel_size_mm);
  std::printf(
      "calibration: board in %d/%d views, rms %.3f px, X_EC error %.4f deg %.3f mm "
      "(1-sigma %.4f deg %.3f mm)\n",
      r.views_board_found, r.views_planned, r.hand_eye.rms_px, c.calibrated_rotation_error_deg,
      c.calibrated_translation_error_mm, r.hand_eye.rotation_std_total_deg,
      r.hand_eye.translation_std_total_mm);
  std::printf("%-11s %7s %10s %10s %10s %9s %9s\n", "extrinsics", "frames", "median_mm", "p95_mm",
              "missing", "mask_iou", "min_iou");
  for (const auto& [name, e, frames] :
       {std::tuple{"nominal", c.nominal, c.nominal_frames},
        std::tuple{"calibrated", c.calibrated, c.calibrated_frames}}) {
    std::printf("%-11s %7d %10.2f %10.2f %10.4f %9.3f %9.3f\n", name, frames, e.depth_median_abs_mm,
                e.depth_p95_abs_mm, e.depth_missing_fraction, e.mask_median_iou, e.mask_min_iou);
  }
  std::printf(
      "RESULT nominal_median_mm=%.3f nominal_p95_mm=%.3f calibrated_median_mm=%.3f "
      "calibrated_p95_mm=%.3f nominal_mask_iou=%.3f calibrated_mask_iou=%.3f "
      "x_ec_error_deg=%.4f x_ec_error_mm=%.3f mount_error_deg=%.3f mount_error_mm=%.2f "
      "views=%d/%d frames=%d\n",
      c.nominal.depth_median_abs_mm, c.nominal.depth_p95_abs_mm, c.calibrated.depth_median_abs_mm,
      c.calibrated.depth_p95_abs_mm, c.nominal.mask_median_iou, c.calibrated.mask_median_iou,
      c.calibrated_rotation_error_deg, c.calibrated_translation_error_mm,
      c.nominal_rotation_error_deg, c.nominal_translation_error_mm, r.views_board_found,
      r.views_planned, c.calibrated_frames);
  return 0;
}
