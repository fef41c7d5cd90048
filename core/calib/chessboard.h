#pragma once
// Chessboard calibration targets: their geometry and their detection in images.
//
// Board frame B (OpenCV's object-point convention): the origin is the first inner corner, x runs
// along a row of inner corners (corner index increasing by 1), y along a column (index
// increasing by `inner_cols`), and z = x × y points *into* the board, away from a camera that
// sees its printed face. Corner (a, b) — column a, row b — is p_BQ = (a s, b s, 0) with s the
// square size in metres, and has index b * inner_cols + a in every corner list.
//
// Canonical ordering: OpenCV's findChessboardCorners may start from either end of the board and
// may return it mirrored. DetectChessboard() fixes both, so that the same physical corner gets
// the same index in every view (needed by hand-eye calibration, where the board is fixed):
//   1. mirrored order (the image of x_B × y_B points toward the camera) -> rows are reversed;
//   2. the inner square between corners 0, 1, inner_cols, inner_cols + 1 must be *dark*;
//      otherwise the order is reversed (a 180° turn of the board in its plane).
// Step 2 only disambiguates boards with inner_cols + inner_rows odd (e.g. 9 x 6), where the
// squares at the two ends have different colours; for other boards the 180° ambiguity remains.
//
// Thread-safe: free functions without shared state.

#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "opencv2/core.hpp"

namespace don::calib {

/// A planar chessboard target, counted in inner corners (where four squares meet).
struct ChessboardGeometry {
  int inner_cols = 9;           ///< inner corners per row (OpenCV's patternSize.width), >= 2
  int inner_rows = 6;           ///< inner corners per column (patternSize.height), >= 2
  double square_size_m = 0.03;  ///< side of one square, metres, > 0

  int num_corners() const { return inner_cols * inner_rows; }
  /// INVALID_ARGUMENT for fewer than 2 x 2 corners or a non-positive square size.
  absl::Status Validate() const;
  /// The corners in B (see the file comment), metres, in index order.
  std::vector<Eigen::Vector3d> CornerPoints_B() const;
};

/// The corners of one board found in one image, pixels (u right, v down), in canonical order.
struct ChessboardDetection {
  std::vector<Eigen::Vector2d> corners_px;
};

struct ChessboardDetectionOptions {
  /// Sub-pixel refinement window half-size is this fraction of the smallest distance between
  /// neighbouring corners, clamped to [3, max_subpixel_half_window_px].
  double subpixel_window_fraction = 0.35;
  int max_subpixel_half_window_px = 11;
  /// Reorder corners canonically (see the file comment). Intrinsics do not need it.
  bool canonical_order = true;
  /// In images narrower than this, a board the detector misses is searched for again in a copy
  /// enlarged to about this width (at most 4x): OpenCV's detector loses squares smaller than
  /// about 10 px (e.g. a 9 x 6 board in a 160 x 120 image). The corners are refined in the
  /// original image either way. 0 disables it.
  int upscale_below_width_px = 640;
};

/// Finds the board in `image` (CV_8UC1, or CV_8UC3 in RGB or BGR order: only its grey level is
/// used) and refines the corners to sub-pixel accuracy. NOT_FOUND when the board (all of its
/// inner corners) is not visible; INVALID_ARGUMENT for an empty or unsupported image.
absl::StatusOr<ChessboardDetection> DetectChessboard(
    const cv::Mat& image, const ChessboardGeometry& board,
    const ChessboardDetectionOptions& options = {});

}  // namespace don::calib
