#pragma once
// Pictures of grasping a point, for `donctl grasp reference --save-dir` and `donctl grasp point
// --save-dir`: a pixel marked on an image, a match heatmap (how close every pixel's descriptor
// is to the reference descriptor), a descriptor image upscaled to its camera image, and the
// planned grasp projected into a view.
//
// Images are CV_8UC3 in B, G, R order (ready for cv::imwrite). Pixels are (u, v): u to the
// right, v down; poses are the API's (X_WC: camera C in the robot base W, OpenCV camera axes),
// metres. Plain functions; thread-compatible.

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "opencv2/core.hpp"
#include "proto/don/v1/common.pb.h"
#include "proto/don/v1/grasping.pb.h"

namespace don::client {

/// The pixel where a camera at `X_WC` with `camera` sees `p_W`; none behind the camera
/// (z <= 1 mm). Distortion is ignored (the simulated camera has none).
std::optional<cv::Point2d> ProjectToPixel(const v1::Pose& X_WC, const v1::CameraIntrinsics& camera,
                                          const v1::Vector3& p_W);

/// Draws a ring and a cross at `at`, with an optional label beside it.
void MarkPixel(cv::Mat& bgr, const cv::Point2d& at, const cv::Scalar& colour,
               const std::string& label = "");

/// Writes `text` on a dark band along the image's top edge (one line per '\n').
void Caption(cv::Mat& bgr, const std::string& text);

/// The match heatmap of `bgr` (the camera image) for one reference descriptor. `descriptors`:
/// the model's descriptors of the image at the model's resolution (height x width x dim
/// float32, the API's Tensor layout; any size, scaled up to the image's). Each pixel's
/// heat is exp(-(d - d_best)^2 / (2 s^2)), s = threshold / 6, of its descriptor distance d to
/// `reference` (d_best: the image's smallest; 1 at the best match, 0.61 a sixth of the
/// threshold further away, 0 for the background), coloured (INFERNO) over a grey copy of the
/// image: where the model sees the point, and how sharply.
/// INVALID_ARGUMENT for sizes that do not match, a reference of another D, threshold <= 0.
absl::StatusOr<cv::Mat> MatchHeatmap(const cv::Mat& bgr, const std::string& descriptors,
                                     int height, int width, int dim,
                                     const std::vector<float>& reference, double threshold);

/// A coloured descriptor image (RGB order, e.g. from ApplyDescriptorColouring) as a BGR
/// picture of `size`, each descriptor pixel a block (nearest-neighbour scaling).
cv::Mat DescriptorPicture(const cv::Mat& rgb, const cv::Size& size);

/// Draws what `response` located and planned into the view `view` (whose image `bgr` is):
/// the located point (cyan), the two finger contacts joined by the closing line (magenta),
/// the approach from the pre-grasp pose (white), and the simulated trial's true point
/// (green) when the response has one.
void DrawGrasp(cv::Mat& bgr, const v1::GraspPointResponse& response, int view,
               const v1::CameraIntrinsics& camera);

/// Writes a BGR picture as PNG, creating its folder. INTERNAL naming the path on failure.
absl::Status WritePicture(const std::filesystem::path& path, const cv::Mat& bgr);

}  // namespace don::client
