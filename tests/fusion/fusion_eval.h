#pragma once
// Evaluation of a processed scene against the simulator's ground truth (tests and reports only:
// the fusion itself never reads ground_truth/).

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <vector>

#include "absl/status/statusor.h"
#include "core/common/status_macros.h"
#include "core/scene/scene_log.h"
#include "core/sim/ground_truth.h"

namespace don::fusion::testing {

struct SceneEvaluation {
  int frames = 0;
  int64_t object_pixels = 0;
  double depth_median_abs_mm = 0;  ///< rendered vs noiseless true depth, on true object pixels
  double depth_p95_abs_mm = 0;
  double depth_missing_fraction = 0;  ///< true object pixels with no rendered depth
  double mask_median_iou = 0;         ///< per frame, frames where the object is in view
  double mask_min_iou = 0;
};

inline double Percentile(std::vector<double> values, double q) {
  if (values.empty()) return NAN;
  const size_t k = std::min(values.size() - 1, static_cast<size_t>(q * (values.size() - 1) + 0.5));
  std::nth_element(values.begin(), values.begin() + k, values.end());
  return values[k];
}

/// `stride` evaluates every stride-th frame.
inline absl::StatusOr<SceneEvaluation> EvaluateScene(const std::filesystem::path& scene_dir,
                                                     int stride = 1) {
  DON_ASSIGN_OR_RETURN(const scene::SceneLog log, scene::SceneLog::Open(scene_dir));
  SceneEvaluation result;
  std::vector<double> errors_mm, ious;
  int64_t missing = 0;
  const std::vector<int> indices = log.FrameIndices();
  for (size_t i = 0; i < indices.size(); i += stride) {
    const int index = indices[i];
    DON_ASSIGN_OR_RETURN(const sim::GroundTruthFrame truth,
                         sim::ReadGroundTruthFrame(log.ground_truth_dir(), index));
    DON_ASSIGN_OR_RETURN(const cv::Mat rendered, log.ReadRenderedDepthMm(index));
    DON_ASSIGN_OR_RETURN(const cv::Mat mask, log.ReadMask(index));
    ++result.frames;
    int64_t intersection = 0, uni = 0, truth_pixels = 0;
    for (int v = 0; v < mask.rows; ++v) {
      for (int u = 0; u < mask.cols; ++u) {
        const bool is_object = truth.instance.at<uint16_t>(v, u) > 0;
        const bool in_mask = mask.at<uint8_t>(v, u) > 0;
        intersection += is_object && in_mask;
        uni += is_object || in_mask;
        truth_pixels += is_object;
        if (!is_object) continue;
        const uint16_t z_mm = rendered.at<uint16_t>(v, u);
        if (z_mm == 0) {
          ++missing;
          continue;
        }
        errors_mm.push_back(std::abs(z_mm - truth.depth_m.at<float>(v, u) * 1000.0));
      }
    }
    result.object_pixels += truth_pixels;
    // Frames with only a sliver of the object in view make IoU meaningless.
    if (truth_pixels >= 200) ious.push_back(static_cast<double>(intersection) / uni);
  }
  result.depth_median_abs_mm = Percentile(errors_mm, 0.5);
  result.depth_p95_abs_mm = Percentile(errors_mm, 0.95);
  result.depth_missing_fraction =
      result.object_pixels > 0 ? static_cast<double>(missing) / result.object_pixels : 1.0;
  result.mask_median_iou = Percentile(ious, 0.5);
  result.mask_min_iou = ious.empty() ? NAN : *std::min_element(ious.begin(), ious.end());
  return result;
}

}  // namespace don::fusion::testing
