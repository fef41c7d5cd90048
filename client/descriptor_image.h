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

}  // namespace don::client
