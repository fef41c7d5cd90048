#include "client/descriptor_image.h"

#include <algorithm>
#include <cstring>
#include <vector>

#include "absl/strings/str_format.h"
#include "opencv2/core.hpp"

namespace don::client {
namespace {

constexpr int kMaxPcaSamples = 20000;

/// Stretches each column of `values` (N x 3, CV_32F) so its 1st..99th percentile maps to 0..255.
cv::Mat StretchToBytes(const cv::Mat& values, int channels_used) {
  cv::Mat rgb(values.rows, 3, CV_8U, cv::Scalar(0));
  for (int c = 0; c < channels_used; ++c) {
    std::vector<float> column(values.rows);
    for (int i = 0; i < values.rows; ++i) column[i] = values.at<float>(i, c);
    std::vector<float> sorted = column;
    const size_t low_at = sorted.size() / 100, high_at = sorted.size() - 1 - sorted.size() / 100;
    std::nth_element(sorted.begin(), sorted.begin() + low_at, sorted.end());
    const float low = sorted[low_at];
    std::nth_element(sorted.begin(), sorted.begin() + high_at, sorted.end());
    const float high = sorted[high_at];
    const float scale = high > low ? 255.f / (high - low) : 0.f;
    for (int i = 0; i < values.rows; ++i) {
      rgb.at<uint8_t>(i, c) =
          cv::saturate_cast<uint8_t>(scale > 0 ? (column[i] - low) * scale : 127.f);
    }
  }
  return rgb;
}

}  // namespace

absl::StatusOr<cv::Mat> DescriptorsToRgb(const std::string& descriptors, int height, int width,
                                         int dim, DescriptorVisualisation method) {
  if (height < 1 || width < 1 || dim < 1) {
    return absl::InvalidArgumentError(
        absl::StrFormat("descriptor image of %dx%d with D = %d is empty", width, height, dim));
  }
  const int64_t pixels = int64_t{height} * width;
  if (static_cast<int64_t>(descriptors.size()) != pixels * dim * 4) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "descriptor image %dx%d with D = %d needs %d bytes, got %d", width, height, dim,
        pixels * dim * 4, descriptors.size()));
  }
  // N x D, float32 (the wire is little-endian, as is every platform this builds for).
  cv::Mat all(static_cast<int>(pixels), dim, CV_32F);
  std::memcpy(all.data, descriptors.data(), descriptors.size());

  cv::Mat projected(static_cast<int>(pixels), 3, CV_32F, cv::Scalar(0));
  int channels_used = std::min(dim, 3);
  if (method == DescriptorVisualisation::kFirstThree || dim <= 1) {
    all.colRange(0, channels_used).copyTo(projected.colRange(0, channels_used));
  } else {
    const int stride = static_cast<int>(std::max<int64_t>(1, pixels / kMaxPcaSamples));
    cv::Mat samples;
    for (int64_t i = 0; i < pixels; i += stride) samples.push_back(all.row(static_cast<int>(i)));
    cv::PCA pca(samples, cv::noArray(), cv::PCA::DATA_AS_ROW, channels_used);
    cv::Mat eigenvectors = pca.eigenvectors.clone();  // components x D
    channels_used = eigenvectors.rows;
    for (int k = 0; k < eigenvectors.rows; ++k) {
      cv::Point max_at;
      double min_value = 0, max_value = 0;
      cv::minMaxLoc(eigenvectors.row(k), &min_value, &max_value, nullptr, &max_at);
      if (-min_value > max_value) eigenvectors.row(k) *= -1;
    }
    cv::Mat centred = all - cv::repeat(pca.mean, all.rows, 1);
    cv::Mat components = centred * eigenvectors.t();  // N x components
    components.copyTo(projected.colRange(0, channels_used));
  }
  cv::Mat bytes = StretchToBytes(projected, channels_used);
  return bytes.reshape(3, height).clone();
}

}  // namespace don::client
