// Fusing with the calibrated extrinsics beats fusing with the nominal ones: a small scene
// (quarter resolution, 2 s scan of the mug) scanned through a mount that is 1.5 degrees and
// 8 mm off, before and after robot-driven calibration (tests/calib/calibration_fusion_eval.h;
// bench/calibration_fusion_bench.cc runs the same at full resolution).

#include <unistd.h>

#include <cstdio>
#include <filesystem>

#include "gtest/gtest.h"
#include "tests/calib/calibration_fusion_eval.h"

namespace don::calib::testing {
namespace {

TEST(CalibrationFusionTest, CalibratedExtrinsicsGiveBetterRenderedDepthThanNominal) {
  const std::filesystem::path out = std::filesystem::temp_directory_path() /
                                    ("calibration_fusion_test_" + std::to_string(getpid()));
  std::filesystem::remove_all(out);
  FusionComparisonOptions options;
  options.camera_scale = 0.25;
  options.scan_duration_s = 2;
  options.eval_stride = 2;
  absl::StatusOr<FusionComparison> comparison = CompareFusionWithCalibration(out, options);
  std::filesystem::remove_all(out);
  ASSERT_TRUE(comparison.ok()) << comparison.status();
  const FusionComparison& c = *comparison;
  std::printf(
      "X_EC error %.3f deg %.2f mm (nominal %.2f deg %.1f mm); rendered depth on object "
      "pixels: nominal median %.2f mm p95 %.2f mm (mask IoU %.3f), calibrated median "
      "%.2f mm p95 %.2f mm (mask IoU %.3f)\n",
      c.calibrated_rotation_error_deg, c.calibrated_translation_error_mm,
      c.nominal_rotation_error_deg, c.nominal_translation_error_mm, c.nominal.depth_median_abs_mm,
      c.nominal.depth_p95_abs_mm, c.nominal.mask_median_iou, c.calibrated.depth_median_abs_mm,
      c.calibrated.depth_p95_abs_mm, c.calibrated.mask_median_iou);
  EXPECT_EQ(c.nominal_frames, c.calibrated_frames);  // the same trajectory
  EXPECT_LT(c.calibrated_rotation_error_deg, 0.5);
  EXPECT_LT(c.calibrated_translation_error_mm, 3.0);
  // Calibrated: close to the noise floor of the 160x120 depth; nominal: far worse. (The p95 bound
  // is 30 mm since the depth-discontinuity filter and 3-voxel truncation: at 160x120 a 3x3
  // neighbourhood spans 4x more of the scene, so more silhouette pixels are dropped; measured
  // 22.7 mm, against 131 mm nominal.)
  EXPECT_LT(c.calibrated.depth_median_abs_mm, 4.0);
  EXPECT_LT(c.calibrated.depth_p95_abs_mm, 30.0);
  EXPECT_LT(2 * c.calibrated.depth_median_abs_mm, c.nominal.depth_median_abs_mm);
  EXPECT_LT(c.calibrated.depth_p95_abs_mm, c.nominal.depth_p95_abs_mm);
  EXPECT_GT(c.calibrated.mask_median_iou, 0.85);
  EXPECT_GT(c.calibrated.mask_median_iou, c.nominal.mask_median_iou);
}

}  // namespace
}  // namespace don::calib::testing
