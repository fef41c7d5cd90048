#pragma once
// A picture of a dense descriptor image: D floats per pixel mapped to RGB.
//
// kPca projects every descriptor onto the 3 principal components of the image's descriptors
// (computed on up to 20,000 evenly strided pixels), so that similar descriptors get similar
// colours whatever D is; each component's sign is fixed so that its largest loading is positive
// (the same image always gives the same colours). kFirstThree uses channels 0, 1, 2 as they are
// (the paper's D = 3 pictures). Either way each output channel is stretched linearly so that its
// 1st..99th percentile spans 0..255; channels beyond D (D < 3) are 0.

#include <string>

#include "absl/status/statusor.h"
#include "opencv2/core.hpp"

namespace don::client {

enum class DescriptorVisualisation { kPca, kFirstThree };

/// `descriptors`: height * width * dim little-endian float32 values, pixel (u, v) at
/// ((v * width) + u) * dim (the API's Tensor layout). Returns CV_8UC3 in R, G, B order.
/// INVALID_ARGUMENT for sizes that do not match or dim < 1.
absl::StatusOr<cv::Mat> DescriptorsToRgb(const std::string& descriptors, int height, int width,
                                         int dim, DescriptorVisualisation method);

/// The mapping DescriptorsToRgb fits to one image, kept to colour other images the same way:
/// the same descriptor gets the same colour in every image coloured with it (what makes
/// descriptor pictures of a reference and of new views comparable by eye).
struct DescriptorColouring {
  int dim = 0;
  int channels = 0;        ///< output channels in use (min(D, 3))
  cv::Mat mean;            ///< 1 x D, CV_32F (zero for kFirstThree)
  cv::Mat components;      ///< channels x D, CV_32F (rows of the identity for kFirstThree)
  float low[3] = {0, 0, 0}, high[3] = {0, 0, 0};  ///< per channel: maps to 0 and 255
};

/// Fits the colouring of `descriptors` (layout and errors as DescriptorsToRgb).
absl::StatusOr<DescriptorColouring> FitDescriptorColouring(const std::string& descriptors,
                                                           int height, int width, int dim,
                                                           DescriptorVisualisation method);
/// Colours `descriptors` with `colouring` (values beyond its range saturate).
/// INVALID_ARGUMENT for sizes that do not match or a D other than the colouring's.
absl::StatusOr<cv::Mat> ApplyDescriptorColouring(const DescriptorColouring& colouring,
                                                 const std::string& descriptors, int height,
                                                 int width, int dim);

}  // namespace don::client
