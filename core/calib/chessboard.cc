#include "core/calib/chessboard.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "opencv2/calib3d.hpp"
#include "opencv2/imgproc.hpp"

namespace don::calib {
namespace {

// Mean grey level of a small patch centred at `centre` (bilinear, sub-pixel).
double PatchMean(const cv::Mat& grey, const Eigen::Vector2d& centre, int half_size) {
  cv::Mat patch;
  const int side = 2 * half_size + 1;
  cv::getRectSubPix(grey, cv::Size(side, side),
                    cv::Point2f(static_cast<float>(centre.x()), static_cast<float>(centre.y())),
                    patch, CV_32F);
  return cv::mean(patch)[0];
}

// Centre of the inner square whose top-left corner (in board indices) is (a, b).
Eigen::Vector2d SquareCentre(const std::vector<Eigen::Vector2d>& c, int cols, int a, int b) {
  const int i = b * cols + a;
  return 0.25 * (c[i] + c[i + 1] + c[i + cols] + c[i + cols + 1]);
}

void MakeCanonical(const cv::Mat& grey, const ChessboardGeometry& board,
                   std::vector<Eigen::Vector2d>* corners) {
  const int cols = board.inner_cols, rows = board.inner_rows;
  std::vector<Eigen::Vector2d>& c = *corners;
  // 1. Handedness: the image of x_B × y_B must point away from the camera, i.e. the 2D cross
  //    product (u right, v down) of the x and y directions must be positive.
  const Eigen::Vector2d dx = c[1] - c[0], dy = c[cols] - c[0];
  if (dx.x() * dy.y() - dx.y() * dy.x() < 0) {
    std::vector<Eigen::Vector2d> mirrored(c.size());
    for (int b = 0; b < rows; ++b)
      for (int a = 0; a < cols; ++a) mirrored[b * cols + a] = c[(rows - 1 - b) * cols + a];
    c = std::move(mirrored);
  }
  // 2. Colour: the first inner square is dark (only decidable when the two ends differ).
  if ((cols + rows) % 2 == 1 && cols >= 3) {
    const double side = std::min((c[1] - c[0]).norm(), (c[cols] - c[0]).norm());
    const int half = std::max(0, static_cast<int>(side * 0.15));
    const double first = PatchMean(grey, SquareCentre(c, cols, 0, 0), half);
    const double next = PatchMean(grey, SquareCentre(c, cols, 1, 0), half);
    if (first > next) std::reverse(c.begin(), c.end());
  }
}

}  // namespace

absl::Status ChessboardGeometry::Validate() const {
  if (inner_cols < 2 || inner_rows < 2) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "chessboard needs at least 2 x 2 inner corners, got %d x %d", inner_cols, inner_rows));
  }
  if (!(square_size_m > 0) || !std::isfinite(square_size_m)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("chessboard square size %g m must be positive", square_size_m));
  }
  return absl::OkStatus();
}

std::vector<Eigen::Vector3d> ChessboardGeometry::CornerPoints_B() const {
  std::vector<Eigen::Vector3d> points;
  points.reserve(num_corners());
  for (int b = 0; b < inner_rows; ++b)
    for (int a = 0; a < inner_cols; ++a)
      points.emplace_back(a * square_size_m, b * square_size_m, 0.0);
  return points;
}

absl::StatusOr<ChessboardDetection> DetectChessboard(const cv::Mat& image,
                                                     const ChessboardGeometry& board,
                                                     const ChessboardDetectionOptions& options) {
  if (absl::Status status = board.Validate(); !status.ok()) return status;
  if (image.empty()) return absl::InvalidArgumentError("chessboard image is empty");
  if (image.depth() != CV_8U || (image.channels() != 1 && image.channels() != 3)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("chessboard image must be CV_8UC1 or CV_8UC3, got type %d", image.type()));
  }
  try {
    cv::Mat grey;
    if (image.channels() == 3) {
      cv::cvtColor(image, grey, cv::COLOR_RGB2GRAY);
    } else {
      grey = image;
    }
    const cv::Size pattern(board.inner_cols, board.inner_rows);
    const int flags =
        cv::CALIB_CB_ADAPTIVE_THRESH | cv::CALIB_CB_NORMALIZE_IMAGE | cv::CALIB_CB_FAST_CHECK;
    std::vector<cv::Point2f> found;
    bool ok = cv::findChessboardCorners(grey, pattern, found, flags);
    if (!ok && grey.cols < options.upscale_below_width_px) {
      // Small squares merge in the detector's quad search; look again at an enlarged copy and
      // map its corners back (resize maps source pixel centre x to (x + 0.5) s - 0.5).
      const int scale =
          std::min(4, (options.upscale_below_width_px + grey.cols - 1) / std::max(1, grey.cols));
      cv::Mat enlarged;
      cv::resize(grey, enlarged, cv::Size(), scale, scale, cv::INTER_LINEAR);
      ok = cv::findChessboardCorners(enlarged, pattern, found, flags);
      for (cv::Point2f& p : found) {
        p = cv::Point2f((p.x + 0.5f) / scale - 0.5f, (p.y + 0.5f) / scale - 0.5f);
      }
    }
    if (!ok || static_cast<int>(found.size()) != board.num_corners()) {
      return absl::NotFoundError(absl::StrFormat("no %d x %d chessboard found in the %d x %d image",
                                                 board.inner_cols, board.inner_rows, image.cols,
                                                 image.rows));
    }
    // Refinement window: well inside one square so that no neighbouring corner enters it.
    double spacing = std::numeric_limits<double>::infinity();
    for (int b = 0; b < board.inner_rows; ++b) {
      for (int a = 0; a < board.inner_cols; ++a) {
        const cv::Point2f& p = found[b * board.inner_cols + a];
        if (a + 1 < board.inner_cols)
          spacing = std::min(spacing, cv::norm(found[b * board.inner_cols + a + 1] - p));
        if (b + 1 < board.inner_rows)
          spacing = std::min(spacing, cv::norm(found[(b + 1) * board.inner_cols + a] - p));
      }
    }
    const int half_window = std::clamp(static_cast<int>(options.subpixel_window_fraction * spacing),
                                       3, std::max(3, options.max_subpixel_half_window_px));
    cv::cornerSubPix(grey, found, cv::Size(half_window, half_window), cv::Size(-1, -1),
                     cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::COUNT, 40, 1e-3));
    ChessboardDetection detection;
    detection.corners_px.reserve(found.size());
    for (const cv::Point2f& p : found) detection.corners_px.emplace_back(p.x, p.y);
    if (options.canonical_order) MakeCanonical(grey, board, &detection.corners_px);
    return detection;
  } catch (const cv::Exception& e) {
    return absl::InternalError(absl::StrCat("OpenCV chessboard detection failed: ", e.what()));
  }
}

}  // namespace don::calib
