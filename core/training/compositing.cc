#include "core/training/compositing.h"

#include <cmath>

#include "opencv2/imgproc.hpp"

namespace don::training {

PastedObject PasteObjectAt(const cv::Mat& source_rgb, const cv::Mat& source_mask, int dx, int dy,
                           cv::Mat* rgb) {
  CV_Assert(source_rgb.type() == CV_8UC3 && source_mask.type() == CV_8UC1 &&
            source_rgb.size() == source_mask.size() && rgb->type() == CV_8UC3);
  PastedObject pasted;
  pasted.dx = dx;
  pasted.dy = dy;
  pasted.mask = cv::Mat::zeros(rgb->size(), CV_8UC1);
  for (int v = 0; v < source_mask.rows; ++v) {
    const int tv = v + dy;
    if (tv < 0 || tv >= rgb->rows) continue;
    const uint8_t* m = source_mask.ptr<uint8_t>(v);
    const cv::Vec3b* from = source_rgb.ptr<cv::Vec3b>(v);
    cv::Vec3b* to = rgb->ptr<cv::Vec3b>(tv);
    uint8_t* mark = pasted.mask.ptr<uint8_t>(tv);
    for (int u = 0; u < source_mask.cols; ++u) {
      const int tu = u + dx;
      if (!m[u] || tu < 0 || tu >= rgb->cols) continue;
      to[tu] = from[u];
      mark[tu] = 1;
    }
  }
  return pasted;
}

PastedObject PasteObjectNear(const cv::Mat& source_rgb, const cv::Mat& source_mask,
                             const cv::Mat& target_mask, std::mt19937* rng, cv::Mat* rgb) {
  const cv::Moments ms = cv::moments(source_mask, true), mt = cv::moments(target_mask, true);
  const cv::Point2d cs = ms.m00 > 0 ? cv::Point2d(ms.m10 / ms.m00, ms.m01 / ms.m00)
                                    : cv::Point2d(source_mask.cols / 2.0, source_mask.rows / 2.0);
  const cv::Point2d ct = mt.m00 > 0 ? cv::Point2d(mt.m10 / mt.m00, mt.m01 / mt.m00)
                                    : cv::Point2d(rgb->cols / 2.0, rgb->rows / 2.0);
  std::uniform_real_distribution<double> spread(-1.0 / 3.0, 1.0 / 3.0);
  const int dx = static_cast<int>(std::lround(ct.x - cs.x + spread(*rng) * rgb->cols));
  const int dy = static_cast<int>(std::lround(ct.y - cs.y + spread(*rng) * rgb->rows));
  return PasteObjectAt(source_rgb, source_mask, dx, dy, rgb);
}

void DropOccludedMatches(const cv::Mat& pasted_a, const cv::Mat& pasted_b,
                         std::vector<int32_t>* matches_a, std::vector<int32_t>* matches_b) {
  CV_Assert(pasted_a.isContinuous() && pasted_b.isContinuous() &&
            matches_a->size() == matches_b->size());
  size_t kept = 0;
  for (size_t k = 0; k < matches_a->size(); ++k) {
    if (pasted_a.data[(*matches_a)[k]] || pasted_b.data[(*matches_b)[k]]) continue;
    (*matches_a)[kept] = (*matches_a)[k];
    (*matches_b)[kept] = (*matches_b)[k];
    ++kept;
  }
  matches_a->resize(kept);
  matches_b->resize(kept);
}

}  // namespace don::training
