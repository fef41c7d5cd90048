#pragma once
// Images between files and the API (proto/don/v1/common.proto): PNG/JPEG files are read with
// OpenCV (BGR in memory) and sent as ENCODING_RGB8; received images are written as PNG
// (RGB8 as 8-bit colour, DEPTH16_MM as 16-bit grey in millimetres, MONO8 as 8-bit grey).

#include <filesystem>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "opencv2/core.hpp"
#include "proto/don/v1/common.pb.h"
#include "proto/don/v1/descriptors.pb.h"

namespace don::client {

/// An image file as ENCODING_RGB8. NOT_FOUND naming the path if it is missing or unreadable.
absl::StatusOr<v1::Image> ReadRgbImage(const std::filesystem::path& path);

/// `image` as a cv::Mat view-independent copy: CV_8UC3 in B, G, R order (ready for imwrite),
/// CV_16UC1 or CV_8UC1. INVALID_ARGUMENT for a size that does not match its encoding.
absl::StatusOr<cv::Mat> ImageToMat(const v1::Image& image);

/// Writes `image` as PNG. INTERNAL naming the path if it cannot be written.
absl::Status WritePng(const std::filesystem::path& path, const v1::Image& image);
/// Writes a CV_8UC3 image in R, G, B order as PNG.
absl::Status WriteRgbPng(const std::filesystem::path& path, const cv::Mat& rgb);

/// An image source from either a frame name ("scenes/ID/frames/N", or "ID/frames/N") or an
/// image file. `frame` and `file` are the flag values; exactly one must be non-empty.
/// INVALID_ARGUMENT naming `frame_flag` / `file_flag` otherwise.
absl::StatusOr<v1::ImageSource> MakeImageSource(const std::string& frame, const std::string& file,
                                                const std::string& frame_flag,
                                                const std::string& file_flag);

/// "scenes/ID/frames/N" or the file's path, for messages.
std::string DescribeSource(const v1::ImageSource& source, const std::string& file);

}  // namespace don::client
