#include "core/model/model_resolution.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_format.h"
#include "opencv2/imgproc.hpp"

namespace don::model {

cv::Size DescriptorImageSize(const cv::Size& image_size, int model_width) {
  if (model_width <= 0 || model_width == image_size.width || image_size.width <= 0) {
    return image_size;
  }
  const int height = std::max(1, static_cast<int>(std::lround(
                                     static_cast<double>(image_size.height) * model_width /
                                     image_size.width)));
  return cv::Size(model_width, height);
}

namespace {

cv::Size PixelCapResolution(int model_width) {
  const int width = model_width > 0 ? model_width : kUnknownModelWidthForPixelCap;
  return cv::Size(width, static_cast<int>(std::lround(width * 0.75)));
}

}  // namespace

int64_t MaxInputPixels(int model_width, double factor) {
  const cv::Size training = PixelCapResolution(model_width);
  return static_cast<int64_t>(
      std::floor(factor * static_cast<double>(training.width) * training.height));
}

absl::Status CheckInputPixels(int64_t width, int64_t height, int model_width, double factor,
                              const std::string& field) {
  const int64_t pixels = width * height;
  const int64_t cap = MaxInputPixels(model_width, factor);
  if (pixels <= cap) return absl::OkStatus();
  const cv::Size training = PixelCapResolution(model_width);
  return absl::InvalidArgumentError(absl::StrFormat(
      "%s: a %dx%d image has %d pixels, more than the %d this model accepts (%g x its %dx%d "
      "training resolution%s); send a smaller image",
      field, width, height, pixels, cap, factor, training.width, training.height,
      model_width > 0 ? "" : ", assumed for a model of unknown resolution"));
}

absl::StatusOr<ScaledDescriptors> DescribeAtModelWidth(const DescribeFunction& describe,
                                                       const cv::Mat& rgb, int model_width) {
  if (rgb.empty() || rgb.type() != CV_8UC3) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "image must be a non-empty CV_8UC3 RGB image (got %dx%d, type %d)", rgb.cols, rgb.rows,
        rgb.type()));
  }
  const cv::Size size = DescriptorImageSize(rgb.size(), model_width);
  ScaledDescriptors result;
  if (size == rgb.size()) {
    absl::StatusOr<cv::Mat> descriptors = describe(rgb);
    if (!descriptors.ok()) return descriptors.status();
    result.descriptors = std::move(*descriptors);
    return result;
  }
  cv::Mat resized;
  cv::resize(rgb, resized, size, 0, 0, size.width < rgb.cols ? cv::INTER_AREA : cv::INTER_LINEAR);
  absl::StatusOr<cv::Mat> descriptors = describe(resized);
  if (!descriptors.ok()) return descriptors.status();
  result.descriptors = std::move(*descriptors);
  result.scale = static_cast<double>(size.width) / rgb.cols;
  return result;
}

absl::StatusOr<ScaledDescriptors> DescribeAtModelWidth(const DescriptorModel& model,
                                                       const cv::Mat& rgb, int model_width) {
  return DescribeAtModelWidth([&model](const cv::Mat& image) { return model.Compute(image); },
                              rgb, model_width);
}

cv::Point InputPixelOfDescriptorPixel(int u, int v, double scale, const cv::Size& input_size) {
  auto map = [scale](int x, int limit) {
    const long mapped = std::lround((x + 0.5) / scale - 0.5);
    return static_cast<int>(std::clamp<long>(mapped, 0, std::max(0, limit - 1)));
  };
  return cv::Point(map(u, input_size.width), map(v, input_size.height));
}

}  // namespace don::model
