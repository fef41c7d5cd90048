#pragma once
// Describing an image at a model's training resolution.
//
// A network sees objects at the scale it was trained at. Run on a larger image (a 640x480
// frame under a model trained at 160x120), its descriptors no longer match the training ones
// and best matches land far off (issue 26 measured 41.5 px median error against 4.5 px). So
// an image is described by resizing it to the model's training width first; the height keeps
// the image's aspect ratio (a 4:3 frame becomes the model's image_width x image_height).
//
// Pixel grids: the input image (W x H) and the descriptor image (w x h) relate by one factor
//   scale = w / W   (descriptor pixels per input pixel),
// with pixel centres at integer coordinates, so that
//   descriptor position = (input position + 0.5) * scale - 0.5
//   input position      = (descriptor position + 0.5) / scale - 0.5,
// the mapping core/model/best_match.h's DescriptorAtFullResolutionPixel and FindSubpixelMatch
// use. Pixels are (u, v): u column (right), v row (down).
//
// Plain functions; thread-safe when `describe` is.

#include <cstdint>
#include <functional>
#include <string>

#include "absl/status/statusor.h"
#include "core/model/descriptor_model.h"
#include "opencv2/core.hpp"

namespace don::model {

/// A descriptor image and how it relates to the image it describes.
struct ScaledDescriptors {
  cv::Mat descriptors;  ///< CV_32FC(D), DescriptorImageSize(input size, model width)
  double scale = 1;     ///< descriptor pixels per input pixel
};

/// The size an image of `image_size` is described at by a model trained `model_width` pixels
/// wide: model_width x round(height * model_width / width). model_width <= 0 (unknown) or
/// equal to the image's width: the image's own size.
cv::Size DescriptorImageSize(const cv::Size& image_size, int model_width);

/// The input-size cap (issue 30: one unauthenticated 4096x4096 upload took 28.6 s of both cores
/// and 3.4 GB). An input may have at most `factor` times the pixels of the model's training
/// resolution, taken as model_width x round(model_width * 3 / 4) (the 4:3 aspect of the DON
/// camera): a model 320 wide at factor 4 takes up to 640x480 = 307,200 pixels. model_width <= 0
/// (unknown, e.g. imported weights): as for a model 640 wide.
inline constexpr int kUnknownModelWidthForPixelCap = 640;
int64_t MaxInputPixels(int model_width, double factor);

/// OK when a `width` x `height` input has at most MaxInputPixels(model_width, factor) pixels;
/// otherwise INVALID_ARGUMENT naming `field`, the input's size and pixels, and the cap. Takes the
/// size alone, so that a front end can check an upload before copying or decoding it.
/// `factor` > 0.
absl::Status CheckInputPixels(int64_t width, int64_t height, int model_width, double factor,
                              const std::string& field);

/// Computes a descriptor image of an RGB image (CV_8UC3, RGB order), as DescriptorModel::Compute.
using DescribeFunction = std::function<absl::StatusOr<cv::Mat>(const cv::Mat& rgb)>;

/// `rgb` (CV_8UC3, RGB, non-empty) resized to DescriptorImageSize (area interpolation when
/// shrinking, as training resizes its images; bilinear when enlarging), then described.
/// INVALID_ARGUMENT for an empty image or another type; `describe`'s errors as they are.
absl::StatusOr<ScaledDescriptors> DescribeAtModelWidth(const DescribeFunction& describe,
                                                       const cv::Mat& rgb, int model_width);
absl::StatusOr<ScaledDescriptors> DescribeAtModelWidth(const DescriptorModel& model,
                                                       const cv::Mat& rgb, int model_width);

/// The input-image pixel whose centre is nearest to descriptor pixel (u, v)'s centre:
/// round((u + 0.5) / scale - 0.5), clamped to the input image `input_size`.
cv::Point InputPixelOfDescriptorPixel(int u, int v, double scale, const cv::Size& input_size);

}  // namespace don::model
