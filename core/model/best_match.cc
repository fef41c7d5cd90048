#include "core/model/best_match.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/common/status_macros.h"
#include "opencv2/imgproc.hpp"

namespace don::model {
namespace {

absl::Status CheckDescriptorImage(const cv::Mat& descriptors) {
  if (descriptors.empty()) return absl::InvalidArgumentError("descriptor image is empty");
  if (descriptors.depth() != CV_32F || descriptors.dims != 2) {
    return absl::InvalidArgumentError(absl::StrCat("descriptor image has OpenCV type ",
                                                   descriptors.type(), " and ", descriptors.dims,
                                                   " dims, expected a 2-D CV_32FC(D) matrix"));
  }
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<std::vector<float>> DescriptorAt(const cv::Mat& descriptors, int u, int v) {
  absl::Status valid = CheckDescriptorImage(descriptors);
  if (!valid.ok()) return valid;
  if (u < 0 || v < 0 || u >= descriptors.cols || v >= descriptors.rows) {
    return absl::InvalidArgumentError(absl::StrCat("pixel (", u, ", ", v, ") outside ",
                                                   descriptors.cols, "x", descriptors.rows,
                                                   " descriptor image"));
  }
  const int dim = descriptors.channels();
  const float* p = descriptors.ptr<float>(v) + static_cast<size_t>(u) * dim;
  return std::vector<float>(p, p + dim);
}

absl::StatusOr<std::vector<float>> DescriptorAtSubpixel(const cv::Mat& descriptors, double x,
                                                        double y) {
  absl::Status valid = CheckDescriptorImage(descriptors);
  if (!valid.ok()) return valid;
  if (!(x >= -0.5 && y >= -0.5 && x <= descriptors.cols - 0.5 && y <= descriptors.rows - 0.5)) {
    return absl::InvalidArgumentError(absl::StrCat("point (", x, ", ", y, ") outside ",
                                                   descriptors.cols, "x", descriptors.rows,
                                                   " descriptor image"));
  }
  const int dim = descriptors.channels();
  const double cx = std::clamp(x, 0.0, descriptors.cols - 1.0);
  const double cy = std::clamp(y, 0.0, descriptors.rows - 1.0);
  const int u0 = static_cast<int>(std::floor(cx)), v0 = static_cast<int>(std::floor(cy));
  const int u1 = std::min(u0 + 1, descriptors.cols - 1), v1 = std::min(v0 + 1, descriptors.rows - 1);
  const float fx = static_cast<float>(cx - u0), fy = static_cast<float>(cy - v0);
  const float w[4] = {(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy};
  const float* p[4] = {descriptors.ptr<float>(v0) + static_cast<size_t>(u0) * dim,
                       descriptors.ptr<float>(v0) + static_cast<size_t>(u1) * dim,
                       descriptors.ptr<float>(v1) + static_cast<size_t>(u0) * dim,
                       descriptors.ptr<float>(v1) + static_cast<size_t>(u1) * dim};
  std::vector<float> out(dim, 0.0f);
  for (int k = 0; k < 4; ++k) {
    for (int d = 0; d < dim; ++d) out[d] += w[k] * p[k][d];
  }
  return out;
}

cv::Point2d RefineSubpixel(const cv::Mat& distance_map, int u, int v) {
  cv::Point2d refined(u, v);
  if (distance_map.empty() || distance_map.type() != CV_32FC1 || u < 0 || v < 0 ||
      u >= distance_map.cols || v >= distance_map.rows) {
    return refined;
  }
  auto vertex = [](double before, double at, double after) {
    if (!std::isfinite(before) || !std::isfinite(after)) return 0.0;
    const double b = before * before, a = at * at, c = after * after;
    const double curvature = b - 2 * a + c;
    if (!(curvature > 0)) return 0.0;
    return std::clamp(0.5 * (b - c) / curvature, -0.5, 0.5);
  };
  const float at = distance_map.at<float>(v, u);
  if (u > 0 && u + 1 < distance_map.cols) {
    refined.x += vertex(distance_map.at<float>(v, u - 1), at, distance_map.at<float>(v, u + 1));
  }
  if (v > 0 && v + 1 < distance_map.rows) {
    refined.y += vertex(distance_map.at<float>(v - 1, u), at, distance_map.at<float>(v + 1, u));
  }
  return refined;
}

absl::Status CheckDescriptorFinite(const std::vector<float>& descriptor) {
  for (size_t i = 0; i < descriptor.size(); ++i) {
    if (!std::isfinite(descriptor[i])) {
      return absl::InvalidArgumentError(absl::StrCat(
          "value [", i, "] of ", descriptor.size(), " is ", descriptor[i],
          "; every descriptor value must be finite"));
    }
  }
  return absl::OkStatus();
}

absl::StatusOr<BestMatch> FindBestMatch(const cv::Mat& descriptors,
                                        const std::vector<float>& reference,
                                        const MatchOptions& options) {
  auto matches = FindBestMatches(descriptors, {reference}, options);
  if (!matches.ok()) return matches.status();
  return std::move(matches->front());
}

absl::StatusOr<std::vector<BestMatch>> FindBestMatches(
    const cv::Mat& descriptors, const std::vector<std::vector<float>>& references,
    const MatchOptions& options) {
  absl::Status valid = CheckDescriptorImage(descriptors);
  if (!valid.ok()) return valid;
  const int dim = descriptors.channels();
  const int rows = descriptors.rows;
  const int cols = descriptors.cols;
  if (references.empty()) return absl::InvalidArgumentError("no reference descriptors given");
  for (size_t r = 0; r < references.size(); ++r) {
    if (static_cast<int>(references[r].size()) != dim) {
      return absl::InvalidArgumentError(absl::StrCat("reference descriptor ", r, " has size ",
                                                     references[r].size(),
                                                     ", the descriptor image has D = ", dim));
    }
    if (absl::Status finite = CheckDescriptorFinite(references[r]); !finite.ok()) {
      return absl::InvalidArgumentError(
          absl::StrCat("reference descriptor ", r, ": ", finite.message()));
    }
  }
  const cv::Mat& mask = options.mask;
  if (!mask.empty()) {
    if (mask.type() != CV_8UC1 || mask.rows != rows || mask.cols != cols) {
      return absl::InvalidArgumentError(
          absl::StrCat("mask is ", mask.cols, "x", mask.rows, " of OpenCV type ", mask.type(),
                       ", expected CV_8UC1 (type ", CV_8UC1, ") ", cols, "x", rows));
    }
    if (cv::countNonZero(mask) == 0) {
      return absl::InvalidArgumentError("mask has no nonzero pixel");
    }
  }

  const size_t count = references.size();
  const float infinity = std::numeric_limits<float>::infinity();
  std::vector<BestMatch> best(count);
  std::vector<float> best_squared(count, infinity);
  std::vector<float*> map_rows(count, nullptr);
  if (options.with_distance_map) {
    for (auto& match : best) match.distance_map.create(rows, cols, CV_32FC1);
  }
  for (int v = 0; v < rows; ++v) {
    const float* row = descriptors.ptr<float>(v);
    const uint8_t* mask_row = mask.empty() ? nullptr : mask.ptr<uint8_t>(v);
    if (options.with_distance_map) {
      for (size_t r = 0; r < count; ++r) map_rows[r] = best[r].distance_map.ptr<float>(v);
    }
    for (int u = 0; u < cols; ++u) {
      const bool candidate = mask_row == nullptr || mask_row[u] != 0;
      const float* d = row + static_cast<size_t>(u) * dim;
      for (size_t r = 0; r < count; ++r) {
        if (!candidate) {
          if (map_rows[r] != nullptr) map_rows[r][u] = infinity;
          continue;
        }
        const float* ref = references[r].data();
        float squared = 0;
        for (int c = 0; c < dim; ++c) {
          const float diff = d[c] - ref[c];
          squared += diff * diff;
        }
        if (map_rows[r] != nullptr) map_rows[r][u] = std::sqrt(squared);
        if (squared < best_squared[r]) {
          best_squared[r] = squared;
          best[r].u = u;
          best[r].v = v;
        }
      }
    }
  }
  for (size_t r = 0; r < count; ++r) best[r].distance = std::sqrt(best_squared[r]);
  return best;
}

absl::StatusOr<std::vector<float>> DescriptorAtFullResolutionPixel(const cv::Mat& descriptors,
                                                                   int u, int v, double scale) {
  if (!(scale > 0)) return absl::InvalidArgumentError("scale must be > 0");
  return DescriptorAtSubpixel(
      descriptors, std::clamp((u + 0.5) * scale - 0.5, -0.5, descriptors.cols - 0.5),
      std::clamp((v + 0.5) * scale - 0.5, -0.5, descriptors.rows - 0.5));
}

absl::StatusOr<SubpixelMatch> FindSubpixelMatch(const cv::Mat& descriptors,
                                                const std::vector<float>& reference,
                                                double scale,
                                                const cv::Mat& full_resolution_mask) {
  if (!(scale > 0)) return absl::InvalidArgumentError("scale must be > 0");
  MatchOptions options;
  if (!full_resolution_mask.empty()) {
    const int width = static_cast<int>(std::lround(descriptors.cols / scale));
    const int height = static_cast<int>(std::lround(descriptors.rows / scale));
    if (full_resolution_mask.type() != CV_8UC1 || std::abs(full_resolution_mask.cols - width) > 1 ||
        std::abs(full_resolution_mask.rows - height) > 1) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "search mask must be CV_8UC1 of the full-resolution image's size (%dx%d), got %dx%d",
          width, height, full_resolution_mask.cols, full_resolution_mask.rows));
    }
    if (cv::countNonZero(full_resolution_mask) == 0) {
      return absl::InvalidArgumentError("search mask has no nonzero pixel");
    }
    const cv::Mat binary = (full_resolution_mask != 0);  // 0 / 255
    cv::Mat coverage;
    cv::resize(binary, coverage, descriptors.size(), 0, 0, cv::INTER_AREA);
    options.mask = coverage >= 128;
    if (cv::countNonZero(options.mask) == 0) options.mask = coverage > 0;
  }
  DON_ASSIGN_OR_RETURN(const BestMatch best, FindBestMatch(descriptors, reference, options));
  const cv::Point2d found = RefineSubpixel(best.distance_map, best.u, best.v);
  return SubpixelMatch{
      cv::Point2d((found.x + 0.5) / scale - 0.5, (found.y + 0.5) / scale - 0.5), best.distance,
      best.distance_map, cv::Point(best.u, best.v)};
}

}  // namespace don::model
