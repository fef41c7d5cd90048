#pragma once
// Best-match search in a descriptor image (paper Sec. 5):
//   u_b = argmin_u |f(I_a)(u_a) - f(I_b)(u)|_2.
//
// Descriptor images are CV_32FC(D), H x W (as DescriptorModel::Compute returns); pixel (u, v) is
// column u, row v. Distances are Euclidean (L2, not squared) in descriptor space. Ties go to the
// first pixel in row-major order. Plain functions on plain types; thread-safe.

#include <opencv2/core.hpp>
#include <vector>

#include "absl/status/statusor.h"

namespace don::model {

struct BestMatch {
  int u = -1;          ///< column of the best pixel
  int v = -1;          ///< row of the best pixel
  float distance = 0;  ///< L2 descriptor distance at (u, v)
  /// CV_32FC1, H x W: the distance at every pixel; +infinity outside the mask. Empty when
  /// MatchOptions::with_distance_map is false.
  cv::Mat distance_map;
};

struct MatchOptions {
  /// Optional CV_8UC1 mask of the descriptor image's size: only pixels with a nonzero mask value
  /// are candidates. Empty = every pixel.
  cv::Mat mask;
  bool with_distance_map = true;
};

/// The descriptor at pixel (u, v). INVALID_ARGUMENT if the pixel is outside the image or the
/// image is not CV_32F.
absl::StatusOr<std::vector<float>> DescriptorAt(const cv::Mat& descriptors, int u, int v);

/// The descriptor at sub-pixel position (x, y) (pixel centres at integer coordinates), bilinearly
/// interpolated between the four nearest pixels (clamped at the border). INVALID_ARGUMENT if
/// (x, y) lies outside [-0.5, W - 0.5] x [-0.5, H - 0.5] or the image is not CV_32F.
absl::StatusOr<std::vector<float>> DescriptorAtSubpixel(const cv::Mat& descriptors, double x,
                                                        double y);

/// Refines a best match (u, v) of `distance_map` (BestMatch::distance_map) to sub-pixel
/// precision: along each axis a parabola through the squared distances at u-1, u, u+1 (squared
/// descriptor distance is locally quadratic in position), its vertex clamped to +-0.5 px. An axis
/// stays at the integer position at the image border, next to an infinite (masked) neighbour, or
/// where the parabola does not open upwards.
cv::Point2d RefineSubpixel(const cv::Mat& distance_map, int u, int v);

/// OK when every value of `descriptor` is finite; INVALID_ARGUMENT quoting the first NaN or
/// infinity and its index otherwise. Against a NaN every distance is NaN and no pixel is ever
/// the best: the search would find nothing and say so with pixel (-1, -1).
absl::Status CheckDescriptorFinite(const std::vector<float>& descriptor);

/// Best match of one reference descriptor (size D). INVALID_ARGUMENT for a size mismatch, a
/// non-finite reference (CheckDescriptorFinite), an empty or non-CV_32F image, a mask of the
/// wrong size or type, or a mask with no nonzero pixel.
absl::StatusOr<BestMatch> FindBestMatch(const cv::Mat& descriptors,
                                        const std::vector<float>& reference,
                                        const MatchOptions& options = {});

/// Between a full-resolution image and its descriptor image, `scale` times as wide, pixel
/// centres map as (u + 0.5) * scale - 0.5. The descriptor at full-resolution pixel (u, v):
/// interpolated at that position (clamped to the image). INVALID_ARGUMENT as
/// DescriptorAtSubpixel, or for scale <= 0.
absl::StatusOr<std::vector<float>> DescriptorAtFullResolutionPixel(const cv::Mat& descriptors,
                                                                   int u, int v, double scale);

/// The best match refined to sub-pixel precision (RefineSubpixel), in full-resolution pixels.
struct SubpixelMatch {
  cv::Point2d uv;      ///< full-resolution pixel (u right, v down)
  float distance = 0;  ///< L2 descriptor distance at the best descriptor pixel
  /// CV_32FC1, the descriptor image's size: the distance at every descriptor pixel, +infinity
  /// outside the mask (BestMatch::distance_map).
  cv::Mat distance_map;
  /// The best descriptor pixel (u column, v row of the descriptor image), before refinement.
  cv::Point descriptor_pixel{-1, -1};
};
/// `full_resolution_mask` (optional, CV_8UC1, the full-resolution image's size): only
/// descriptor pixels whose cell is at least half inside the mask are candidates (any overlap,
/// if no cell is). INVALID_ARGUMENT for a mask of another type or size, or an empty one.
absl::StatusOr<SubpixelMatch> FindSubpixelMatch(const cv::Mat& descriptors,
                                                const std::vector<float>& reference,
                                                double scale,
                                                const cv::Mat& full_resolution_mask = cv::Mat());

/// Best match of each of several reference descriptors (one pass over the image); errors as
/// FindBestMatch.
absl::StatusOr<std::vector<BestMatch>> FindBestMatches(
    const cv::Mat& descriptors, const std::vector<std::vector<float>>& references,
    const MatchOptions& options = {});

}  // namespace don::model
