#include "core/model/model_folder.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/common/status_macros.h"
#include "core/model/best_match.h"
#include "yaml-cpp/yaml.h"

namespace don::model {
namespace fs = std::filesystem;

double ModelFolder::DefaultMatchThreshold() const {
  return statistics ? kDefaultMatchThresholdFactor * statistics->match_threshold : 0.0;
}

absl::StatusOr<DescriptorStatistics> ReadDescriptorStatistics(const fs::path& path) {
  std::error_code error;
  if (!fs::exists(path, error)) {
    return absl::NotFoundError(absl::StrCat(path.string(), " does not exist"));
  }
  try {
    const YAML::Node stats = YAML::LoadFile(path.string());
    const auto number = [&](const char* key) { return stats[key] ? stats[key].as<double>() : 0.0; };
    DescriptorStatistics statistics;
    statistics.match_distance_p50 = number("match_distance_p50");
    statistics.match_distance_p95 = number("match_distance_p95");
    statistics.nonmatch_distance_p05 = number("nonmatch_distance_p05");
    statistics.nonmatch_distance_p50 = number("nonmatch_distance_p50");
    statistics.match_threshold = number("match_threshold");
    statistics.samples = stats["samples"] ? stats["samples"].as<int>() : 0;
    return statistics;
  } catch (const YAML::Exception& e) {
    return absl::DataLossError(absl::StrCat(path.string(), ": ", e.what()));
  }
}

absl::StatusOr<ModelFolder> ReadModelFolder(const fs::path& path) {
  std::error_code error;
  ModelFolder folder;
  const bool is_dir = fs::is_directory(path, error);
  folder.dir = is_dir ? path : path.parent_path();
  folder.weights_path = is_dir ? path / kWeightsFileName : path;
  if (!fs::exists(folder.weights_path, error)) {
    return absl::NotFoundError(absl::StrCat("no model weights at ", folder.weights_path.string()));
  }
  const fs::path config_path = folder.dir / kConfigFileName;
  if (fs::exists(config_path, error)) {
    try {
      const YAML::Node config = YAML::LoadFile(config_path.string());
      if (config["image_width"]) folder.image_width = config["image_width"].as<int>();
      if (config["image_height"]) folder.image_height = config["image_height"].as<int>();
    } catch (const YAML::Exception& e) {
      return absl::DataLossError(absl::StrCat(config_path.string(), ": ", e.what()));
    }
  }
  absl::StatusOr<DescriptorStatistics> statistics =
      ReadDescriptorStatistics(folder.dir / kDescriptorStatsFileName);
  if (statistics.ok()) {
    folder.statistics = *statistics;
  } else if (!absl::IsNotFound(statistics.status())) {
    return statistics.status();
  }
  return folder;
}

absl::StatusOr<std::vector<float>> ReferenceDescriptorAt(const DescribeFunction& describe,
                                                         const cv::Mat& rgb, int image_width, int u,
                                                         int v) {
  if (u < 0 || v < 0 || u >= rgb.cols || v >= rgb.rows) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "pixel (%d, %d) outside the %dx%d reference image", u, v, rgb.cols, rgb.rows));
  }
  DON_ASSIGN_OR_RETURN(const ScaledDescriptors described,
                       DescribeAtModelWidth(describe, rgb, image_width));
  return DescriptorAtFullResolutionPixel(described.descriptors, u, v, described.scale);
}

}  // namespace don::model
