#include "client/grasp_pictures.h"

#include <algorithm>
#include <cmath>
#include <cstring>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "opencv2/imgcodecs.hpp"
#include "opencv2/imgproc.hpp"

namespace don::client {
namespace {

// R_WC of a unit quaternion (w, x, y, z), row-major.
cv::Matx33d RotationOf(const v1::Quaternion& q) {
  const double w = q.w(), x = q.x(), y = q.y(), z = q.z();
  return cv::Matx33d(1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
                     2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                     2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y));
}

cv::Point Rounded(const cv::Point2d& p) {
  return cv::Point(static_cast<int>(std::lround(p.x)), static_cast<int>(std::lround(p.y)));
}

int Thickness(const cv::Mat& image) { return std::max(1, image.cols / 320); }

}  // namespace

std::optional<cv::Point2d> ProjectToPixel(const v1::Pose& X_WC, const v1::CameraIntrinsics& camera,
                                          const v1::Vector3& p_W) {
  const cv::Matx33d R_WC = RotationOf(X_WC.rotation());
  const cv::Vec3d p_WC(X_WC.translation_m().x(), X_WC.translation_m().y(),
                       X_WC.translation_m().z());
  // p_C = R_WC^T (p_W - p_WC)
  const cv::Vec3d p_C = R_WC.t() * (cv::Vec3d(p_W.x(), p_W.y(), p_W.z()) - p_WC);
  if (!(p_C[2] > 1e-3)) return std::nullopt;
  return cv::Point2d(camera.fx() * p_C[0] / p_C[2] + camera.cx(),
                     camera.fy() * p_C[1] / p_C[2] + camera.cy());
}

void MarkPixel(cv::Mat& bgr, const cv::Point2d& at, const cv::Scalar& colour,
               const std::string& label) {
  const int radius = std::max(4, bgr.cols / 64);
  const int thickness = Thickness(bgr) + 1;
  const cv::Point p = Rounded(at);
  cv::circle(bgr, p, radius + 1, cv::Scalar(0, 0, 0), thickness + 2, cv::LINE_AA);
  cv::circle(bgr, p, radius, colour, thickness, cv::LINE_AA);
  cv::drawMarker(bgr, p, colour, cv::MARKER_CROSS, radius * 4, Thickness(bgr), cv::LINE_AA);
  if (!label.empty()) {
    const double scale = 0.4 * std::max(0.25, bgr.cols / 640.0);
    const cv::Point text_at(p.x + radius + 4, p.y - radius - 2);
    cv::putText(bgr, label, text_at, cv::FONT_HERSHEY_SIMPLEX, scale, cv::Scalar(0, 0, 0),
                Thickness(bgr) + 2, cv::LINE_AA);
    cv::putText(bgr, label, text_at, cv::FONT_HERSHEY_SIMPLEX, scale, colour, Thickness(bgr),
                cv::LINE_AA);
  }
}

void Caption(cv::Mat& bgr, const std::string& text) {
  const std::vector<std::string> lines = absl::StrSplit(text, '\n');
  // 0.42 (18 px lines) at 640 px wide, in proportion for other widths.
  const double size = std::max(0.25, bgr.cols / 640.0);
  const double scale = 0.42 * size;
  const int line_height = static_cast<int>(std::lround(18 * size));
  const int band = line_height * static_cast<int>(lines.size()) + 6;
  cv::Mat top = bgr.rowRange(0, std::min(band, bgr.rows));
  top *= 0.35;
  for (size_t i = 0; i < lines.size(); ++i) {
    cv::putText(bgr, lines[i], cv::Point(6, line_height * static_cast<int>(i + 1)),
                cv::FONT_HERSHEY_SIMPLEX, scale, cv::Scalar(255, 255, 255), Thickness(bgr),
                cv::LINE_AA);
  }
}

absl::StatusOr<cv::Mat> MatchHeatmap(const cv::Mat& bgr, const std::string& descriptors,
                                     int height, int width, int dim,
                                     const std::vector<float>& reference, double threshold) {
  if (height < 1 || width < 1 || dim < 1 ||
      static_cast<int64_t>(descriptors.size()) != int64_t{height} * width * dim * 4) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "descriptor image %dx%d with D = %d does not match its %d bytes", width, height, dim,
        descriptors.size()));
  }
  if (static_cast<int>(reference.size()) != dim) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "reference descriptor has D = %d, the descriptor image D = %d", reference.size(), dim));
  }
  if (!(threshold > 0)) {
    return absl::InvalidArgumentError(absl::StrFormat("match threshold is %g; need > 0", threshold));
  }
  cv::Mat distance(height, width, CV_32F);
  const float* values = reinterpret_cast<const float*>(descriptors.data());
  for (int v = 0; v < height; ++v) {
    for (int u = 0; u < width; ++u) {
      const float* d = values + (int64_t{v} * width + u) * dim;
      double squared = 0;
      for (int k = 0; k < dim; ++k) squared += (d[k] - reference[k]) * (d[k] - reference[k]);
      distance.at<float>(v, u) = static_cast<float>(std::sqrt(squared));
    }
  }
  double best = 0;
  cv::minMaxLoc(distance, &best);
  const double sigma = threshold / 6;
  cv::Mat heat(height, width, CV_32F);
  for (int v = 0; v < height; ++v) {
    for (int u = 0; u < width; ++u) {
      const double excess = distance.at<float>(v, u) - best;
      heat.at<float>(v, u) = static_cast<float>(std::exp(-excess * excess / (2 * sigma * sigma)));
    }
  }
  cv::Mat heat_full, heat_bytes, coloured, grey, grey_bgr, picture;
  cv::resize(heat, heat_full, bgr.size(), 0, 0, cv::INTER_LINEAR);
  heat_full.convertTo(heat_bytes, CV_8U, 255.0);
  cv::applyColorMap(heat_bytes, coloured, cv::COLORMAP_INFERNO);
  cv::cvtColor(bgr, grey, cv::COLOR_BGR2GRAY);
  cv::cvtColor(grey, grey_bgr, cv::COLOR_GRAY2BGR);
  cv::addWeighted(grey_bgr, 0.35, coloured, 0.65, 0, picture);
  return picture;
}

cv::Mat DescriptorPicture(const cv::Mat& rgb, const cv::Size& size) {
  cv::Mat bgr, scaled;
  cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
  cv::resize(bgr, scaled, size, 0, 0, cv::INTER_NEAREST);
  return scaled;
}

void DrawGrasp(cv::Mat& bgr, const v1::GraspPointResponse& response, int view,
               const v1::CameraIntrinsics& camera) {
  if (view < 0 || view >= response.views_size()) return;
  const v1::Pose& X_WC = response.views(view).x_wc();
  const int thickness = Thickness(bgr) + 1;
  if (response.has_grasp()) {
    const v1::PlannedGrasp& grasp = response.grasp();
    const auto a = ProjectToPixel(X_WC, camera, grasp.contact_a_w());
    const auto b = ProjectToPixel(X_WC, camera, grasp.contact_b_w());
    const auto g = ProjectToPixel(X_WC, camera, grasp.x_wg().translation_m());
    const auto pre = ProjectToPixel(X_WC, camera, grasp.x_wg_pregrasp().translation_m());
    if (g && pre) {
      cv::arrowedLine(bgr, Rounded(*pre), Rounded(*g), cv::Scalar(255, 255, 255), thickness,
                      cv::LINE_AA, 0, 0.15);
    }
    if (a && b) {
      const cv::Scalar magenta(255, 0, 255);
      cv::line(bgr, Rounded(*a), Rounded(*b), magenta, thickness, cv::LINE_AA);
      for (const cv::Point2d& contact : {*a, *b}) {
        cv::circle(bgr, Rounded(contact), std::max(3, bgr.cols / 90), magenta, cv::FILLED,
                   cv::LINE_AA);
      }
    }
  }
  if (response.has_simulated_trial()) {
    if (auto truth = ProjectToPixel(X_WC, camera, response.simulated_trial().p_w_true())) {
      MarkPixel(bgr, *truth, cv::Scalar(0, 255, 0), "true");
    }
  }
  if (response.has_point()) {
    if (auto located = ProjectToPixel(X_WC, camera, response.point().p_w())) {
      MarkPixel(bgr, *located, cv::Scalar(255, 255, 0), "located");
    }
  }
}

absl::Status WritePicture(const std::filesystem::path& path, const cv::Mat& bgr) {
  std::error_code error;
  if (path.has_parent_path()) std::filesystem::create_directories(path.parent_path(), error);
  bool written = false;
  try {
    written = !error && cv::imwrite(path.string(), bgr);
  } catch (const cv::Exception& e) {
    return absl::InternalError(absl::StrCat("cannot write ", path.string(), ": ", e.what()));
  }
  if (!written) return absl::InternalError(absl::StrCat("cannot write ", path.string()));
  return absl::OkStatus();
}

}  // namespace don::client
