#pragma once
// Evaluation figures drawn with OpenCV (no plotting library): the CDF of normalised pixel error
// for several methods on one axis (paper Fig. 4), descriptor images as RGB, and match-distance
// heatmaps for single queries.
//
// Every function returns a CV_8UC3 image in BGR order, ready for cv::imwrite. Inputs in RGB order
// (the scene log's) are converted. Pixels are (u, v) = (column, row). Thread-safe (no state).

#include <opencv2/core.hpp>
#include <string>
#include <vector>

namespace don::eval {

struct CdfCurve {
  std::string label;
  std::vector<double> normalized_errors;  ///< pixel error / image diagonal, one per query
};

/// Fraction of queries with normalised error <= x on the y axis, x from 0 to `max_x`; a dashed
/// vertical line marks `threshold` (the paper's 13 %), and the legend gives each curve's value
/// there. `title` goes on top.
cv::Mat DrawCdfPlot(const std::vector<CdfCurve>& curves, const std::string& title,
                    double max_x = 0.5, double threshold = 0.13);

/// A fixed linear map from D-dimensional descriptors to RGB, fitted once (on the first frames a
/// model sees) and applied to every frame, so the same colour means the same descriptor
/// everywhere. D <= 3: the channels themselves; D > 3: the first three principal components.
/// Each output channel is stretched so that its 1st..99th percentile over the fitting pixels
/// spans 0..255.
class DescriptorColoring {
 public:
  /// `descriptor_images`: CV_32FC(D) images, all with the same D; at least one.
  static DescriptorColoring Fit(const std::vector<cv::Mat>& descriptor_images);
  /// CV_8UC3, BGR, same size as `descriptors`.
  cv::Mat Render(const cv::Mat& descriptors) const;

 private:
  cv::Mat mean_;   // 1 x D, CV_32F
  cv::Mat basis_;  // 3 x D, CV_32F (rows beyond D zero)
  float low_[3] = {0, 0, 0}, high_[3] = {1, 1, 1};
};

/// One method's distance map for a query.
struct HeatmapPanel {
  std::string label;
  cv::Mat distance_map;  ///< CV_32F at any resolution covering B (stretched to B's size)
  cv::Point2d found_b;   ///< the method's best match, B's full-resolution pixels
};

/// Reference image A with the query pixel marked, then one panel per method: B under a colour map
/// of the distance (red = close, blue = far, stretched between the map's minimum and its median)
/// with the true match (green circle) and the found match (white cross) marked. Each panel is
/// `panel_width` px wide.
cv::Mat DrawMatchHeatmap(const cv::Mat& rgb_a, const cv::Point2d& query_a, const cv::Mat& rgb_b,
                         const cv::Point2d& true_b, const std::vector<HeatmapPanel>& panels,
                         int panel_width = 320);

/// Images side by side (same height after scaling to `height`), each with a caption above.
cv::Mat LabelledRow(const std::vector<cv::Mat>& bgr_images,
                    const std::vector<std::string>& captions, int height = 240);

}  // namespace don::eval
