#pragma once
// Camera intrinsics from chessboard images (Zhang's method through OpenCV's calibrateCamera),
// with per-view reprojection errors and rejection of bad views.
//
// Model: geometry::PinholeCamera, plumb-bob distortion (k1, k2, p1, p2, k3; OpenCV order, see
// geometry/camera.h). Pixels (u right, v down), pixel centres at integer coordinates — the same
// convention as OpenCV's corner detector and calibrateCamera, so no offset is applied.
//
// View rejection: after each calibration the views' RMS reprojection errors are compared with
// their median; the worst view is dropped when its RMS exceeds both
// `reject_factor` × median and `reject_min_px`, and the camera is recalibrated, until no view
// qualifies, `max_rejected_views` are gone or only `min_views` remain.
//
// Thread-safe: free functions without shared state.

#include <filesystem>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "core/calib/chessboard.h"
#include "core/geometry/camera.h"
#include "core/geometry/rigid_transform.h"

namespace don::calib {

struct IntrinsicsOptions {
  ChessboardGeometry board;
  /// Fewest views with a detected board (after rejection) to calibrate from, >= 3.
  int min_views = 5;
  double reject_factor = 2.5;
  double reject_min_px = 0.3;
  int max_rejected_views = 3;
  /// Estimate k3 (the sixth-order radial term); off by default, it over-fits small sets.
  bool estimate_k3 = false;
};

/// One image's corners, named (file name, or any label for messages).
struct IntrinsicsView {
  std::string name;
  ChessboardDetection detection;
};

struct IntrinsicsViewReport {
  std::string name;
  bool board_found = false;  ///< false: the board was not detected (the view was never used)
  bool rejected = false;     ///< dropped as an outlier (its RMS is against the final camera)
  double rms_px = 0;         ///< RMS reprojection error of its corners, pixels
  geometry::RigidTransform X_CB = geometry::RigidTransform::Identity();  ///< board in camera
};

struct IntrinsicsReport {
  geometry::PinholeCamera camera = geometry::PinholeCamera::Carmine();
  /// RMS reprojection error over all corners of the used views, pixels.
  double rms_px = 0;
  int num_views_used = 0;
  std::vector<IntrinsicsViewReport> views;  ///< one per input, in input order
};

/// Calibrates from corners already detected in images of size width x height.
/// INVALID_ARGUMENT for a bad board or image size, a view with the wrong corner count, or fewer
/// than `min_views` views; INTERNAL if OpenCV fails.
absl::StatusOr<IntrinsicsReport> CalibrateIntrinsics(const std::vector<IntrinsicsView>& views,
                                                     int width, int height,
                                                     const IntrinsicsOptions& options = {});

/// Reads the images (all of the same size), detects the board in each and calibrates.
/// NOT_FOUND for an unreadable file; FAILED_PRECONDITION, naming the files, when the board is
/// found in fewer than `min_views` images; INVALID_ARGUMENT for fewer than `min_views` paths
/// or images of different sizes.
absl::StatusOr<IntrinsicsReport> CalibrateIntrinsicsFromFiles(
    const std::vector<std::filesystem::path>& image_paths, const IntrinsicsOptions& options = {});

}  // namespace don::calib
