#pragma once
// Hand-crafted dense descriptor baselines (issue 5, item 3): SIFT (Lowe 2004) and ORB (Rublee et
// al. 2011) descriptors from OpenCV, computed at the reference pixel of image A and at every
// `stride_px`-th pixel of image B, matched by nearest neighbour in descriptor space (L2 for SIFT,
// Hamming for ORB) over the whole of B — the same "best match over the image" rule the
// descriptor networks are scored with (paper Sec. 5), at a grid stride instead of every pixel.
// The found pixel is the grid point's full-resolution coordinate, so a stride s adds up to
// s/sqrt(2) px of quantisation error; say which stride a table used.
//
// Descriptors are computed at one fixed scale (no keypoint detection): SIFT with 4x4 spatial bins
// of `sift_bin_px` pixels (a 4*bin px window), ORB on its 31x31 patch after OpenCV's 7x7 Gaussian
// blur. Orientation: upright (angle 0) by default; with `oriented`, every pixel gets ORB's
// intensity-centroid angle (moments over a radius-15 disc), used by both descriptors, which buys
// rotation invariance at the price of noisy angles on low-texture surfaces.
//
// Images are CV_8UC3 in RGB order (the scene log's order); pixels (u, v) = (column, row).
// Keypoint angles are in degrees, measured in image coordinates (y down), as OpenCV's are.
// Thread-compatible: one matcher per thread.

#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "absl/status/statusor.h"

namespace don::eval {

enum class FeatureKind { kSift, kOrb };

struct DenseFeatureOptions {
  FeatureKind kind = FeatureKind::kSift;
  int stride_px = 4;         ///< grid step in image B, >= 1
  float sift_bin_px = 8.0f;  ///< SIFT spatial bin width (window = 4 bins)
  bool oriented = false;     ///< per-pixel intensity-centroid orientation
};

/// Descriptors of image B on the grid u = offset + i*stride, v = offset + j*stride
/// (offset = stride / 2), row-major: row j*cols + i of `descriptors`.
struct DescriptorGrid {
  cv::Mat descriptors;  ///< N x 128 CV_32F (SIFT) or N x 32 CV_8U (ORB)
  int cols = 0, rows = 0, stride = 1, offset = 0;
  cv::Point2d Pixel(int index) const {
    return {static_cast<double>(offset + (index % cols) * stride),
            static_cast<double>(offset + (index / cols) * stride)};
  }
};

struct FeatureMatch {
  cv::Point2d pixel;     ///< best grid point, full-resolution pixels of B
  float distance = 0;    ///< descriptor distance there (L2, or Hamming bits)
  cv::Mat distance_map;  ///< CV_32F, rows x cols of the grid: the distance at every grid point
};

class DenseFeatureMatcher {
 public:
  /// INVALID_ARGUMENT for a stride < 1 or a bin width <= 0.
  static absl::StatusOr<DenseFeatureMatcher> Create(const DenseFeatureOptions& options);

  /// "SIFT dense s4" / "ORB dense s4" (+ " oriented").
  std::string Name() const;
  const DenseFeatureOptions& options() const { return options_; }

  /// Descriptors at arbitrary pixels (one row each, in order). INVALID_ARGUMENT for a wrong
  /// image type or a pixel outside the image.
  absl::StatusOr<cv::Mat> DescribeAt(const cv::Mat& rgb,
                                     const std::vector<cv::Point2f>& pixels) const;
  /// Descriptors on the stride grid of the whole image.
  absl::StatusOr<DescriptorGrid> DescribeGrid(const cv::Mat& rgb) const;
  /// Nearest grid point of each row of `references` (from DescribeAt). Ties go to the first grid
  /// point in row-major order.
  absl::StatusOr<std::vector<FeatureMatch>> Match(const cv::Mat& references,
                                                  const DescriptorGrid& grid) const;
  /// Distance between two descriptor rows of this kind (L2 or Hamming).
  double Distance(const cv::Mat& a, const cv::Mat& b) const;

 private:
  explicit DenseFeatureMatcher(const DenseFeatureOptions& options) : options_(options) {}
  DenseFeatureOptions options_;
};

/// ORB's intensity-centroid orientation at every pixel of a CV_8UC1 image: atan2(m01, m10) in
/// degrees [0, 360), moments over a disc of `radius_px` (image coordinates, y down). CV_32F.
cv::Mat IntensityCentroidAngles(const cv::Mat& gray, int radius_px = 15);

}  // namespace don::eval
