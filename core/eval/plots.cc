#include "core/eval/plots.h"

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>

#include "absl/strings/str_format.h"
#include "core/common/status_macros.h"

namespace don::eval {
namespace {

const cv::Scalar kWhite(255, 255, 255), kBlack(0, 0, 0), kGrid(225, 225, 225);
constexpr int kFont = cv::FONT_HERSHEY_SIMPLEX;

// Distinct BGR colours (Tableau 10).
const cv::Scalar kPalette[] = {{180, 119, 31},  {14, 127, 255}, {44, 160, 44},   {40, 39, 214},
                               {189, 103, 148}, {75, 86, 140},  {194, 119, 227}, {127, 127, 127},
                               {34, 189, 188},  {207, 190, 23}};

void Text(cv::Mat& image, const std::string& text, cv::Point origin, double scale,
          const cv::Scalar& colour = kBlack, int thickness = 1) {
  cv::putText(image, text, origin, kFont, scale, colour, thickness, cv::LINE_AA);
}

cv::Size TextSize(const std::string& text, double scale, int thickness = 1) {
  int baseline = 0;
  return cv::getTextSize(text, kFont, scale, thickness, &baseline);
}

void DashedLine(cv::Mat& image, cv::Point a, cv::Point b, const cv::Scalar& colour, int dash = 8) {
  const double length = cv::norm(b - a);
  const cv::Point2d step = cv::Point2d(b - a) * (1.0 / std::max(1.0, length));
  for (double t = 0; t < length; t += 2 * dash) {
    const cv::Point2d p = cv::Point2d(a) + step * t;
    const cv::Point2d q = cv::Point2d(a) + step * std::min(length, t + dash);
    cv::line(image, p, q, colour, 1, cv::LINE_AA);
  }
}

cv::Mat ToBgr(const cv::Mat& rgb) {
  cv::Mat bgr;
  if (rgb.channels() == 1) {
    cv::cvtColor(rgb, bgr, cv::COLOR_GRAY2BGR);
  } else {
    cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
  }
  return bgr;
}

void MarkCross(cv::Mat& image, cv::Point2d p, const cv::Scalar& colour) {
  const int r = 7;
  for (int pass = 0; pass < 2; ++pass) {
    const cv::Scalar c = pass == 0 ? kBlack : colour;
    const int t = pass == 0 ? 4 : 2;
    cv::line(image, p + cv::Point2d(-r, -r), p + cv::Point2d(r, r), c, t, cv::LINE_AA);
    cv::line(image, p + cv::Point2d(-r, r), p + cv::Point2d(r, -r), c, t, cv::LINE_AA);
  }
}

void MarkCircle(cv::Mat& image, cv::Point2d p, const cv::Scalar& colour) {
  cv::circle(image, p, 8, kBlack, 4, cv::LINE_AA);
  cv::circle(image, p, 8, colour, 2, cv::LINE_AA);
}

}  // namespace

cv::Mat DrawCdfPlot(const std::vector<CdfCurve>& curves, const std::string& title, double max_x,
                    double threshold) {
  DON_CHECK(max_x > 0);
  const int left = 90, top = 60, width = 640, height = 480, legend_width = 360, bottom = 80;
  cv::Mat canvas(top + height + bottom, left + width + legend_width, CV_8UC3, kWhite);
  auto to_px = [&](double x, double y) {
    return cv::Point2d(left + x / max_x * width, top + (1.0 - y) * height);
  };
  // Grid and ticks.
  const double x_step = max_x <= 0.25 ? 0.025 : 0.05;
  for (int i = 0; i * x_step <= max_x + 1e-9; ++i) {
    const double x = i * x_step;
    const cv::Point2d p = to_px(x, 0);
    cv::line(canvas, to_px(x, 0), to_px(x, 1), kGrid, 1);
    cv::line(canvas, p, p + cv::Point2d(0, 6), kBlack, 1);
    const std::string label = absl::StrFormat("%.2f", x);
    Text(canvas, label, cv::Point(p.x - TextSize(label, 0.45).width / 2, p.y + 24), 0.45);
  }
  for (int i = 0; i <= 10; ++i) {
    const double y = i / 10.0;
    const cv::Point2d p = to_px(0, y);
    cv::line(canvas, to_px(0, y), to_px(max_x, y), kGrid, 1);
    cv::line(canvas, p, p - cv::Point2d(6, 0), kBlack, 1);
    const std::string label = absl::StrFormat("%.1f", y);
    Text(canvas, label, cv::Point(p.x - 12 - TextSize(label, 0.45).width, p.y + 5), 0.45);
  }
  cv::rectangle(canvas, to_px(0, 1), to_px(max_x, 0), kBlack, 1);
  if (threshold > 0 && threshold < max_x) {
    DashedLine(canvas, to_px(threshold, 0), to_px(threshold, 1), kBlack);
    const std::string label = absl::StrFormat("%.0f%% of diagonal", threshold * 100);
    Text(canvas, label, cv::Point(to_px(threshold, 0).x + 5, top + height - 8), 0.45);
  }
  // Axis labels and title.
  const std::string x_label = "pixel error / image diagonal";
  Text(canvas, x_label,
       cv::Point(left + width / 2 - TextSize(x_label, 0.6).width / 2, top + height + 55), 0.6);
  {
    const std::string y_label = "fraction of queries with error <= x";
    const cv::Size size = TextSize(y_label, 0.6);
    cv::Mat label(size.height + 10, size.width + 4, CV_8UC3, kWhite);
    Text(label, y_label, cv::Point(2, size.height + 2), 0.6);
    cv::Mat rotated;
    cv::rotate(label, rotated, cv::ROTATE_90_COUNTERCLOCKWISE);
    const int y0 = std::max(0, top + height / 2 - rotated.rows / 2);
    if (y0 + rotated.rows <= canvas.rows)
      rotated.copyTo(canvas(cv::Rect(8, y0, rotated.cols, rotated.rows)));
  }
  Text(canvas, title, cv::Point(left, 35), 0.65, kBlack, 2);
  // Curves: the empirical CDF sampled at every pixel column.
  for (size_t c = 0; c < curves.size(); ++c) {
    std::vector<double> sorted = curves[c].normalized_errors;
    std::sort(sorted.begin(), sorted.end());
    if (sorted.empty()) continue;
    std::vector<cv::Point> points;
    for (int col = 0; col <= width; ++col) {
      const double x = max_x * col / width;
      const double y =
          static_cast<double>(std::upper_bound(sorted.begin(), sorted.end(), x) - sorted.begin()) /
          sorted.size();
      const cv::Point2d p = to_px(x, y);
      points.emplace_back(std::lround(p.x), std::lround(p.y));
    }
    cv::polylines(canvas, points, false, kPalette[c % 10], 2, cv::LINE_AA);
  }
  // Legend: colour, label, value at the threshold.
  int y = top + 10;
  Text(canvas, absl::StrFormat("method (fraction <= %.0f%%)", threshold * 100),
       cv::Point(left + width + 20, y + 5), 0.5, kBlack, 1);
  y += 28;
  for (size_t c = 0; c < curves.size(); ++c) {
    const auto& e = curves[c].normalized_errors;
    const double at = e.empty()
                          ? NAN
                          : static_cast<double>(std::count_if(
                                e.begin(), e.end(), [&](double v) { return v <= threshold; })) /
                                e.size();
    cv::line(canvas, cv::Point(left + width + 20, y), cv::Point(left + width + 50, y),
             kPalette[c % 10], 3, cv::LINE_AA);
    std::string label = curves[c].label;
    if (label.size() > 26) label = label.substr(0, 25) + "~";
    Text(canvas, absl::StrFormat("%s (%.2f)", label, at), cv::Point(left + width + 58, y + 5), 0.5);
    y += 26;
  }
  return canvas;
}

DescriptorColoring DescriptorColoring::Fit(const std::vector<cv::Mat>& images) {
  DON_CHECK(!images.empty());
  const int dim = images.front().channels();
  DON_CHECK(images.front().depth() == CV_32F);
  // Up to ~60k pixels in total, evenly strided.
  int total = 0;
  for (const auto& image : images) {
    DON_CHECK(image.channels() == dim && image.depth() == CV_32F);
    total += image.rows * image.cols;
  }
  const int stride = std::max(1, total / 60000);
  std::vector<float> values;
  for (const auto& image : images) {
    const cv::Mat flat = image.reshape(1, image.rows * image.cols);
    for (int r = 0; r < flat.rows; r += stride) {
      const float* p = flat.ptr<float>(r);
      if (!std::isfinite(p[0])) continue;
      values.insert(values.end(), p, p + dim);
    }
  }
  DescriptorColoring coloring;
  coloring.mean_ = cv::Mat::zeros(1, dim, CV_32F);
  coloring.basis_ = cv::Mat::zeros(3, dim, CV_32F);
  const cv::Mat data(static_cast<int>(values.size() / dim), dim, CV_32F, values.data());
  if (data.rows == 0) return coloring;
  if (dim <= 3) {
    for (int k = 0; k < dim; ++k) coloring.basis_.at<float>(k, k) = 1.f;
  } else {
    cv::PCA pca(data, cv::noArray(), cv::PCA::DATA_AS_ROW, 3);
    pca.mean.convertTo(coloring.mean_, CV_32F);
    pca.eigenvectors.convertTo(coloring.basis_, CV_32F);
  }
  cv::Mat projected = (data - cv::repeat(coloring.mean_, data.rows, 1)) * coloring.basis_.t();
  for (int k = 0; k < 3; ++k) {
    std::vector<float> channel(projected.rows);
    for (int r = 0; r < projected.rows; ++r) channel[r] = projected.at<float>(r, k);
    std::sort(channel.begin(), channel.end());
    coloring.low_[k] = channel[channel.size() / 100];
    coloring.high_[k] = channel[channel.size() - 1 - channel.size() / 100];
  }
  return coloring;
}

cv::Mat DescriptorColoring::Render(const cv::Mat& descriptors) const {
  DON_CHECK(descriptors.channels() == basis_.cols && descriptors.depth() == CV_32F);
  const cv::Mat flat = descriptors.reshape(1, descriptors.rows * descriptors.cols);
  cv::Mat projected = (flat - cv::repeat(mean_, flat.rows, 1)) * basis_.t();  // N x 3
  cv::Mat bgr(descriptors.rows, descriptors.cols, CV_8UC3);
  for (int r = 0; r < flat.rows; ++r) {
    cv::Vec3b& out = bgr.at<cv::Vec3b>(r / descriptors.cols, r % descriptors.cols);
    for (int k = 0; k < 3; ++k) {
      const float range = high_[k] - low_[k];
      const float t = range > 1e-12f ? (projected.at<float>(r, k) - low_[k]) / range : 0.5f;
      out[2 - k] = cv::saturate_cast<uint8_t>(255.f * std::clamp(t, 0.f, 1.f));  // RGB -> BGR
    }
  }
  return bgr;
}

cv::Mat LabelledRow(const std::vector<cv::Mat>& images, const std::vector<std::string>& captions,
                    int height) {
  DON_CHECK(images.size() == captions.size() && !images.empty());
  const int caption_height = 30, gap = 6;
  std::vector<cv::Mat> scaled;
  int width = 0;
  for (const auto& image : images) {
    cv::Mat s;
    const int w =
        std::max(1, static_cast<int>(std::lround(image.cols * height / double(image.rows))));
    cv::resize(image, s, cv::Size(w, height), 0, 0, cv::INTER_AREA);
    width += w + gap;
    scaled.push_back(s);
  }
  cv::Mat row(height + caption_height, width - gap, CV_8UC3, kWhite);
  int x = 0;
  for (size_t i = 0; i < scaled.size(); ++i) {
    scaled[i].copyTo(row(cv::Rect(x, caption_height, scaled[i].cols, height)));
    std::string caption = captions[i];
    double scale = 0.5;
    while (scale > 0.3 && TextSize(caption, scale).width > scaled[i].cols - 4) scale -= 0.05;
    Text(row, caption, cv::Point(x + 2, caption_height - 9), scale);
    x += scaled[i].cols + gap;
  }
  return row;
}

cv::Mat DrawMatchHeatmap(const cv::Mat& rgb_a, const cv::Point2d& query_a, const cv::Mat& rgb_b,
                         const cv::Point2d& true_b, const std::vector<HeatmapPanel>& panels,
                         int panel_width) {
  std::vector<cv::Mat> images;
  std::vector<std::string> captions;
  cv::Mat a = ToBgr(rgb_a);
  MarkCircle(a, query_a, cv::Scalar(0, 255, 255));
  images.push_back(a);
  captions.push_back("reference A (query: yellow)");
  cv::Mat gray_b;
  cv::cvtColor(rgb_b, gray_b, cv::COLOR_RGB2GRAY);
  cv::cvtColor(gray_b, gray_b, cv::COLOR_GRAY2BGR);
  for (const auto& panel : panels) {
    DON_CHECK(panel.distance_map.type() == CV_32FC1);
    cv::Mat map;
    cv::resize(panel.distance_map, map, rgb_b.size(), 0, 0, cv::INTER_NEAREST);
    std::vector<float> finite;
    for (int r = 0; r < map.rows; r += 2)
      for (int c = 0; c < map.cols; c += 2)
        if (std::isfinite(map.at<float>(r, c))) finite.push_back(map.at<float>(r, c));
    float low = 0, mid = 1;
    if (!finite.empty()) {
      std::sort(finite.begin(), finite.end());
      low = finite.front();
      mid = finite[finite.size() / 2];
    }
    cv::Mat heat8(map.size(), CV_8UC1);
    for (int r = 0; r < map.rows; ++r) {
      for (int c = 0; c < map.cols; ++c) {
        const float d = map.at<float>(r, c);
        const float t =
            !std::isfinite(d) || mid <= low ? 1.f : std::clamp((d - low) / (mid - low), 0.f, 1.f);
        heat8.at<uint8_t>(r, c) = cv::saturate_cast<uint8_t>(255.f * (1.f - t));
      }
    }
    cv::Mat heat;
    cv::applyColorMap(heat8, heat, cv::COLORMAP_JET);
    cv::Mat blended;
    cv::addWeighted(heat, 0.65, gray_b, 0.35, 0, blended);
    MarkCircle(blended, true_b, cv::Scalar(0, 255, 0));
    MarkCross(blended, panel.found_b, kWhite);
    images.push_back(blended);
    captions.push_back(
        absl::StrFormat("%s: err %.0f px", panel.label, cv::norm(panel.found_b - true_b)));
  }
  const int height =
      std::max(1, static_cast<int>(std::lround(panel_width * rgb_a.rows / double(rgb_a.cols))));
  cv::Mat row = LabelledRow(images, captions, height);
  // Key below.
  cv::Mat key(26, row.cols, CV_8UC3, kWhite);
  Text(key,
       "B panels: red = close in descriptor space, blue = far (min..median); green circle = true "
       "match, white cross = best match",
       cv::Point(4, 18), 0.45);
  cv::Mat out;
  cv::vconcat(row, key, out);
  return out;
}

}  // namespace don::eval
