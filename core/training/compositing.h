#pragma once
// Synthetic multi-object scenes (paper §4.1.iii): layering the masked pixels of an object from
// another scene onto a training image, and pruning the matches the pasted object hides.
//
// Images are CV_8UC3 RGB, masks CV_8UC1 (non-zero = object); pixels are addressed by flat
// index v * W + u. Thread-safe: free functions.

#include <cstdint>
#include <random>
#include <vector>

#include "opencv2/core.hpp"

namespace don::training {

struct PastedObject {
  cv::Mat mask;    ///< CV_8UC1, the target image's size: 1 where pixels were pasted
  int dx = 0, dy = 0;  ///< shift from source to target pixel coordinates
};

/// Pastes the object pixels of (source_rgb, source_mask) into *rgb, shifted by (dx, dy).
/// Source pixels that land outside *rgb are dropped. Sizes of source and target may differ.
PastedObject PasteObjectAt(const cv::Mat& source_rgb, const cv::Mat& source_mask, int dx, int dy,
                           cv::Mat* rgb);

/// Pastes with a random shift that puts the source object's centroid within a third of the
/// image size of the centroid of `target_mask` (so the objects overlap often, as in clutter).
PastedObject PasteObjectNear(const cv::Mat& source_rgb, const cv::Mat& source_mask,
                             const cv::Mat& target_mask, std::mt19937* rng, cv::Mat* rgb);

/// Removes the matches (a[k], b[k]) whose pixel in A is covered by `pasted_a` or whose pixel in
/// B is covered by `pasted_b`; keeps the order of the rest.
void DropOccludedMatches(const cv::Mat& pasted_a, const cv::Mat& pasted_b,
                         std::vector<int32_t>* matches_a, std::vector<int32_t>* matches_b);

}  // namespace don::training
