#include "client/descriptor_image.h"

#include <algorithm>
#include <cstring>
#include <vector>

#include "absl/strings/str_format.h"
#include "opencv2/core.hpp"

namespace don::client {
namespace {

constexpr int kMaxPcaSamples = 20000;

absl::Status CheckSizes(const std::string& descriptors, int height, int width, int dim) {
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
  return absl::OkStatus();
}

// N x D, float32 (the wire is little-endian, as is every platform this builds for).
cv::Mat AsRows(const std::string& descriptors, int height, int width, int dim) {
  cv::Mat all(height * width, dim, CV_32F);
  std::memcpy(all.data, descriptors.data(), descriptors.size());
  return all;
}

// N x channels: the descriptors projected on the colouring's components.
cv::Mat Project(const DescriptorColouring& colouring, const cv::Mat& all) {
  cv::Mat centred = all - cv::repeat(colouring.mean, all.rows, 1);
  return centred * colouring.components.t();
}

}  // namespace

absl::StatusOr<DescriptorColouring> FitDescriptorColouring(const std::string& descriptors,
                                                           int height, int width, int dim,
                                                           DescriptorVisualisation method) {
  if (absl::Status sizes = CheckSizes(descriptors, height, width, dim); !sizes.ok()) return sizes;
  const cv::Mat all = AsRows(descriptors, height, width, dim);
  const int pixels = all.rows;
  DescriptorColouring colouring;
  colouring.dim = dim;
  colouring.channels = std::min(dim, 3);
  if (method == DescriptorVisualisation::kFirstThree || dim <= 1) {
    colouring.mean = cv::Mat::zeros(1, dim, CV_32F);
    colouring.components = cv::Mat::eye(colouring.channels, dim, CV_32F);
  } else {
    const int stride = std::max(1, pixels / kMaxPcaSamples);
    cv::Mat samples;
    for (int i = 0; i < pixels; i += stride) samples.push_back(all.row(i));
    cv::PCA pca(samples, cv::noArray(), cv::PCA::DATA_AS_ROW, colouring.channels);
    colouring.mean = pca.mean.clone();
    colouring.components = pca.eigenvectors.clone();  // components x D
    colouring.channels = colouring.components.rows;
    for (int k = 0; k < colouring.components.rows; ++k) {
      double min_value = 0, max_value = 0;
      cv::minMaxLoc(colouring.components.row(k), &min_value, &max_value);
      if (-min_value > max_value) colouring.components.row(k) *= -1;
    }
  }
  // Each channel's 1st..99th percentile spans 0..255.
  const cv::Mat projected = Project(colouring, all);
  for (int c = 0; c < colouring.channels; ++c) {
    std::vector<float> sorted(projected.rows);
    for (int i = 0; i < projected.rows; ++i) sorted[i] = projected.at<float>(i, c);
    const size_t low_at = sorted.size() / 100, high_at = sorted.size() - 1 - sorted.size() / 100;
    std::nth_element(sorted.begin(), sorted.begin() + low_at, sorted.end());
    colouring.low[c] = sorted[low_at];
    std::nth_element(sorted.begin(), sorted.begin() + high_at, sorted.end());
    colouring.high[c] = sorted[high_at];
  }
  return colouring;
}

absl::StatusOr<cv::Mat> ApplyDescriptorColouring(const DescriptorColouring& colouring,
                                                 const std::string& descriptors, int height,
                                                 int width, int dim) {
  if (absl::Status sizes = CheckSizes(descriptors, height, width, dim); !sizes.ok()) return sizes;
  if (dim != colouring.dim) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "descriptors have D = %d but the colouring was fitted to D = %d", dim, colouring.dim));
  }
  const cv::Mat projected = Project(colouring, AsRows(descriptors, height, width, dim));
  cv::Mat rgb(projected.rows, 3, CV_8U, cv::Scalar(0));
  for (int c = 0; c < colouring.channels; ++c) {
    const float low = colouring.low[c], high = colouring.high[c];
    const float scale = high > low ? 255.f / (high - low) : 0.f;
    for (int i = 0; i < projected.rows; ++i) {
      rgb.at<uint8_t>(i, c) = cv::saturate_cast<uint8_t>(
          scale > 0 ? (projected.at<float>(i, c) - low) * scale : 127.f);
    }
  }
  return rgb.reshape(3, height).clone();
}

absl::StatusOr<cv::Mat> DescriptorsToRgb(const std::string& descriptors, int height, int width,
                                         int dim, DescriptorVisualisation method) {
  absl::StatusOr<DescriptorColouring> colouring =
      FitDescriptorColouring(descriptors, height, width, dim, method);
  if (!colouring.ok()) return colouring.status();
  return ApplyDescriptorColouring(*colouring, descriptors, height, width, dim);
}

}  // namespace don::client
