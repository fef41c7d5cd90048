#include "core/eval/dense_feature_baseline.h"

#include <cmath>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/common/status_macros.h"

namespace don::eval {
namespace {

// ORB drops keypoints within edgeThreshold (31) px of the border; pad by more than that and
// shift the keypoints, so border pixels get descriptors of the reflected image.
constexpr int kOrbPatch = 31;
constexpr int kOrbPad = 40;

absl::Status CheckRgb(const cv::Mat& rgb) {
  if (rgb.empty() || rgb.type() != CV_8UC3) {
    return absl::InvalidArgumentError(
        absl::StrFormat("dense features need a non-empty CV_8UC3 RGB image, got type %d size %dx%d",
                        rgb.type(), rgb.cols, rgb.rows));
  }
  return absl::OkStatus();
}

}  // namespace

cv::Mat IntensityCentroidAngles(const cv::Mat& gray, int radius_px) {
  DON_CHECK(gray.type() == CV_8UC1 && radius_px >= 1);
  const int size = 2 * radius_px + 1;
  cv::Mat kernel_x(size, size, CV_32F, cv::Scalar(0)), kernel_y(size, size, CV_32F, cv::Scalar(0));
  for (int dy = -radius_px; dy <= radius_px; ++dy) {
    for (int dx = -radius_px; dx <= radius_px; ++dx) {
      if (dx * dx + dy * dy > radius_px * radius_px) continue;
      kernel_x.at<float>(dy + radius_px, dx + radius_px) = static_cast<float>(dx);
      kernel_y.at<float>(dy + radius_px, dx + radius_px) = static_cast<float>(dy);
    }
  }
  cv::Mat image, m10, m01;
  gray.convertTo(image, CV_32F);
  // filter2D correlates: m10(u, v) = sum_{dx, dy in disc} dx * I(u + dx, v + dy).
  cv::filter2D(image, m10, CV_32F, kernel_x, cv::Point(-1, -1), 0, cv::BORDER_REFLECT_101);
  cv::filter2D(image, m01, CV_32F, kernel_y, cv::Point(-1, -1), 0, cv::BORDER_REFLECT_101);
  cv::Mat angles;
  cv::phase(m10, m01, angles, /*angleInDegrees=*/true);  // atan2(m01, m10) in [0, 360)
  return angles;
}

absl::StatusOr<DenseFeatureMatcher> DenseFeatureMatcher::Create(
    const DenseFeatureOptions& options) {
  if (options.stride_px < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("stride_px must be >= 1, got ", options.stride_px));
  }
  if (!(options.sift_bin_px > 0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("sift_bin_px must be > 0, got ", options.sift_bin_px));
  }
  return DenseFeatureMatcher(options);
}

std::string DenseFeatureMatcher::Name() const {
  return absl::StrCat(options_.kind == FeatureKind::kSift ? "SIFT" : "ORB", " dense s",
                      options_.stride_px, options_.oriented ? " oriented" : "");
}

double DenseFeatureMatcher::Distance(const cv::Mat& a, const cv::Mat& b) const {
  return cv::norm(a, b, options_.kind == FeatureKind::kSift ? cv::NORM_L2 : cv::NORM_HAMMING);
}

absl::StatusOr<cv::Mat> DenseFeatureMatcher::DescribeAt(
    const cv::Mat& rgb, const std::vector<cv::Point2f>& pixels) const {
  DON_RETURN_IF_ERROR(CheckRgb(rgb));
  for (const auto& p : pixels) {
    if (!(p.x >= 0 && p.y >= 0 && p.x <= rgb.cols - 1 && p.y <= rgb.rows - 1)) {
      return absl::InvalidArgumentError(
          absl::StrFormat("pixel (%.1f, %.1f) outside %dx%d image", p.x, p.y, rgb.cols, rgb.rows));
    }
  }
  cv::Mat gray;
  cv::cvtColor(rgb, gray, cv::COLOR_RGB2GRAY);
  cv::Mat angles;
  if (options_.oriented) angles = IntensityCentroidAngles(gray);
  const bool sift = options_.kind == FeatureKind::kSift;
  const float offset = sift ? 0.f : static_cast<float>(kOrbPad);
  std::vector<cv::KeyPoint> keypoints;
  keypoints.reserve(pixels.size());
  for (size_t i = 0; i < pixels.size(); ++i) {
    cv::KeyPoint k;
    k.pt = pixels[i] + cv::Point2f(offset, offset);
    // SIFT: OpenCV's descriptor uses scl = size / 2 and bins of 3 * scl px (SIFT_DESCR_SCL_FCTR).
    k.size = sift ? options_.sift_bin_px * 2.f / 3.f : static_cast<float>(kOrbPatch);
    k.angle = options_.oriented
                  ? angles.at<float>(cv::Point(std::lround(pixels[i].x), std::lround(pixels[i].y)))
                  : 0.f;
    k.octave = 0;
    k.class_id = static_cast<int>(i);
    keypoints.push_back(k);
  }
  cv::Mat computed;
  try {
    if (sift) {
      cv::SIFT::create()->compute(gray, keypoints, computed);
    } else {
      cv::Mat padded;
      cv::copyMakeBorder(gray, padded, kOrbPad, kOrbPad, kOrbPad, kOrbPad, cv::BORDER_REFLECT_101);
      cv::ORB::create(500, 1.2f, /*nlevels=*/1, /*edgeThreshold=*/kOrbPatch, 0, 2,
                      cv::ORB::HARRIS_SCORE, kOrbPatch)
          ->compute(padded, keypoints, computed);
    }
  } catch (const cv::Exception& e) {
    return absl::InternalError(absl::StrCat("OpenCV descriptor computation failed: ", e.what()));
  }
  // OpenCV may drop or reorder keypoints; put rows back by class_id and insist on all of them.
  if (keypoints.size() != pixels.size() || computed.rows != static_cast<int>(pixels.size())) {
    return absl::InternalError(
        absl::StrFormat("OpenCV kept %d of %d keypoints", computed.rows, pixels.size()));
  }
  cv::Mat descriptors(computed.rows, computed.cols, computed.type());
  std::vector<bool> seen(pixels.size(), false);
  for (size_t r = 0; r < keypoints.size(); ++r) {
    const int id = keypoints[r].class_id;
    DON_CHECK(id >= 0 && id < static_cast<int>(pixels.size()) && !seen[id]);
    seen[id] = true;
    computed.row(static_cast<int>(r)).copyTo(descriptors.row(id));
  }
  return descriptors;
}

absl::StatusOr<DescriptorGrid> DenseFeatureMatcher::DescribeGrid(const cv::Mat& rgb) const {
  DON_RETURN_IF_ERROR(CheckRgb(rgb));
  DescriptorGrid grid;
  grid.stride = options_.stride_px;
  grid.offset = options_.stride_px / 2;
  grid.cols = (rgb.cols - grid.offset + grid.stride - 1) / grid.stride;
  grid.rows = (rgb.rows - grid.offset + grid.stride - 1) / grid.stride;
  std::vector<cv::Point2f> pixels;
  pixels.reserve(static_cast<size_t>(grid.cols) * grid.rows);
  for (int j = 0; j < grid.rows; ++j)
    for (int i = 0; i < grid.cols; ++i)
      pixels.emplace_back(static_cast<float>(grid.offset + i * grid.stride),
                          static_cast<float>(grid.offset + j * grid.stride));
  DON_ASSIGN_OR_RETURN(grid.descriptors, DescribeAt(rgb, pixels));
  return grid;
}

absl::StatusOr<std::vector<FeatureMatch>> DenseFeatureMatcher::Match(
    const cv::Mat& references, const DescriptorGrid& grid) const {
  if (references.empty() || grid.descriptors.empty() || references.cols != grid.descriptors.cols ||
      references.type() != grid.descriptors.type()) {
    return absl::InvalidArgumentError(
        absl::StrFormat("descriptor mismatch: references %dx%d type %d, grid %dx%d type %d",
                        references.rows, references.cols, references.type(), grid.descriptors.rows,
                        grid.descriptors.cols, grid.descriptors.type()));
  }
  const bool sift = options_.kind == FeatureKind::kSift;
  cv::Mat distances;  // references.rows x N
  try {
    cv::batchDistance(references, grid.descriptors, distances, sift ? CV_32F : CV_32S,
                      cv::noArray(), sift ? cv::NORM_L2 : cv::NORM_HAMMING);
  } catch (const cv::Exception& e) {
    return absl::InternalError(absl::StrCat("batchDistance failed: ", e.what()));
  }
  if (!sift) distances.convertTo(distances, CV_32F);
  std::vector<FeatureMatch> matches;
  matches.reserve(references.rows);
  for (int q = 0; q < references.rows; ++q) {
    const float* row = distances.ptr<float>(q);
    int best = 0;
    for (int k = 1; k < distances.cols; ++k)
      if (row[k] < row[best]) best = k;
    FeatureMatch match;
    match.pixel = grid.Pixel(best);
    match.distance = row[best];
    match.distance_map = distances.row(q).clone().reshape(1, grid.rows);
    matches.push_back(std::move(match));
  }
  return matches;
}

}  // namespace don::eval
