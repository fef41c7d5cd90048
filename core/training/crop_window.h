#pragma once
// Training crops (TrainerOptions::crop_width): a window of fixed size over an image, placed at
// random where it holds as much of the object mask as fits, and the flat pixel indices of the
// supervision carried into it.
//
// Pixels are addressed by flat index v * W + u (W: the image width, or the window's inside it).
// Thread-safe: free functions; the random engine is the caller's.

#include <cstdint>
#include <random>

#include "opencv2/core.hpp"

namespace don::training {

/// A window.width x window.height window inside `mask`'s image (CV_8UC1, non-zero = object).
/// Along each axis, when the mask's bounding box fits in the window, the window holds all of it;
/// when it does not, the window lies inside the box. Drawn uniformly among such positions. An
/// empty mask: anywhere. The window must fit in the image.
cv::Rect RandomWindowOverMask(const cv::Mat& mask, cv::Size window, std::mt19937* rng);

/// Flat index `flat` of an image `image_width` wide, as a flat index of `window`; -1 when the
/// pixel lies outside the window.
int32_t ToWindowIndex(int32_t flat, int image_width, const cv::Rect& window);

}  // namespace don::training
