#include "core/training/crop_window.h"

#include <algorithm>

#include "opencv2/imgproc.hpp"

namespace don::training {
namespace {

// The start of a `size`-long window on [0, extent) holding as much of [lo, hi) as fits.
int RandomStart(int lo, int hi, int size, int extent, std::mt19937* rng) {
  int first, last;
  if (hi <= lo) {
    first = 0, last = extent - size;
  } else if (hi - lo <= size) {
    first = hi - size, last = lo;
  } else {
    first = lo, last = hi - size;
  }
  first = std::clamp(first, 0, extent - size);
  last = std::clamp(last, first, extent - size);
  return std::uniform_int_distribution<int>(first, last)(*rng);
}

}  // namespace

cv::Rect RandomWindowOverMask(const cv::Mat& mask, cv::Size window, std::mt19937* rng) {
  const cv::Rect box = cv::boundingRect(mask);
  return {RandomStart(box.x, box.x + box.width, window.width, mask.cols, rng),
          RandomStart(box.y, box.y + box.height, window.height, mask.rows, rng), window.width,
          window.height};
}

int32_t ToWindowIndex(int32_t flat, int image_width, const cv::Rect& window) {
  const int u = flat % image_width - window.x, v = flat / image_width - window.y;
  if (u < 0 || v < 0 || u >= window.width || v >= window.height) return -1;
  return v * window.width + u;
}

}  // namespace don::training
