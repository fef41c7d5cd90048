#pragma once
// The model folder: what training writes (core/training/trainer.cc, Train) and every front end
// reads back, through this one reader.
//
//   <dir>/model.pt               weights (DescriptorModel::Save / Load)
//   <dir>/config.yaml            the training options; image_width / image_height: the training
//                                resolution, the size descriptors are computed at
//   <dir>/descriptor_stats.yaml  descriptor distances of true matches and random pairs on the
//                                training scenes; match_threshold: the 95th percentile of the
//                                true-match distances (the model's calibrated threshold)
//   <dir>/training_log.csv       per-step loss (not read here)
//
// Also here: the default match threshold every front end uses, and the reference descriptor of
// a pixel at the model's resolution (core/model/model_resolution.h).
// Plain functions and value types; thread-safe.

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "core/model/model_resolution.h"
#include "opencv2/core.hpp"

namespace don::model {

inline constexpr char kWeightsFileName[] = "model.pt";
inline constexpr char kConfigFileName[] = "config.yaml";
inline constexpr char kDescriptorStatsFileName[] = "descriptor_stats.yaml";

/// descriptor_stats.yaml: L2 descriptor distances (the descriptor's units).
struct DescriptorStatistics {
  double match_distance_p50 = 0;
  double match_distance_p95 = 0;
  double nonmatch_distance_p05 = 0;
  double nonmatch_distance_p50 = 0;
  double match_threshold = 0;  ///< calibrated on within-scene pairs; 0 when absent
  int samples = 0;
};

/// A best match is accepted when its distance is at most this factor times the model's
/// calibrated match_threshold, unless the caller gives a threshold. The calibration uses
/// within-scene training pairs; matches in new configurations (other poses, deformation,
/// lighting) are farther, and every grasp figure in docs/results.md was measured at 1.5x.
inline constexpr double kDefaultMatchThresholdFactor = 1.5;

struct ModelFolder {
  std::filesystem::path dir;
  std::filesystem::path weights_path;  ///< dir / model.pt
  /// The training resolution (config.yaml); 0 when the folder has no config (e.g. imported
  /// weights): descriptors are then computed at the input's resolution.
  int image_width = 0;
  int image_height = 0;
  std::optional<DescriptorStatistics> statistics;  ///< absent without descriptor_stats.yaml

  /// kDefaultMatchThresholdFactor x the calibrated threshold; 0 without statistics.
  double DefaultMatchThreshold() const;
};

/// Reads the folder `path` names: the folder itself or its weights file. NOT_FOUND when the
/// weights file is missing; DATA_LOSS naming the file when config.yaml or descriptor_stats.yaml
/// exists but cannot be parsed. A missing config or statistics file is not an error.
absl::StatusOr<ModelFolder> ReadModelFolder(const std::filesystem::path& path);

/// One descriptor_stats.yaml. NOT_FOUND when missing, DATA_LOSS when unparsable.
absl::StatusOr<DescriptorStatistics> ReadDescriptorStatistics(const std::filesystem::path& path);

/// The reference descriptor of full-resolution pixel (u, v) of `rgb` (described at the model's
/// width, DescribeAtModelWidth of model_resolution.h, and interpolated at the pixel's centre).
/// INVALID_ARGUMENT for a pixel outside the image.
absl::StatusOr<std::vector<float>> ReferenceDescriptorAt(const DescribeFunction& describe,
                                                         const cv::Mat& rgb, int image_width, int u,
                                                         int v);

}  // namespace don::model
