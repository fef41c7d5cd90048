#include "client/images.h"

#include <cstring>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "opencv2/imgcodecs.hpp"
#include "opencv2/imgproc.hpp"

namespace don::client {

absl::StatusOr<v1::Image> ReadRgbImage(const std::filesystem::path& path) {
  cv::Mat bgr;
  try {
    bgr = cv::imread(path.string(), cv::IMREAD_COLOR);
  } catch (const cv::Exception& e) {
    return absl::NotFoundError(absl::StrCat("cannot read image ", path.string(), ": ", e.what()));
  }
  if (bgr.empty()) {
    return absl::NotFoundError(
        absl::StrCat("cannot read image ", path.string(), " (missing or not an image file)"));
  }
  cv::Mat rgb;
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  v1::Image image;
  image.set_width(rgb.cols);
  image.set_height(rgb.rows);
  image.set_encoding(v1::Image::ENCODING_RGB8);
  std::string* data = image.mutable_data();
  data->resize(static_cast<size_t>(rgb.total() * rgb.elemSize()));
  for (int row = 0; row < rgb.rows; ++row) {
    std::memcpy(data->data() + static_cast<size_t>(row) * rgb.cols * 3, rgb.ptr(row),
                static_cast<size_t>(rgb.cols) * 3);
  }
  return image;
}

absl::StatusOr<cv::Mat> ImageToMat(const v1::Image& image) {
  int type = 0;
  switch (image.encoding()) {
    case v1::Image::ENCODING_RGB8:
      type = CV_8UC3;
      break;
    case v1::Image::ENCODING_DEPTH16_MM:
      type = CV_16UC1;
      break;
    case v1::Image::ENCODING_MONO8:
      type = CV_8UC1;
      break;
    default:
      return absl::InvalidArgumentError(
          absl::StrCat("image encoding ", v1::Image::Encoding_Name(image.encoding()),
                       " cannot be written"));
  }
  cv::Mat mat(image.height(), image.width(), type);
  if (image.width() <= 0 || image.height() <= 0 ||
      image.data().size() != mat.total() * mat.elemSize()) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "%dx%d %s image has %d bytes of data", image.width(), image.height(),
        v1::Image::Encoding_Name(image.encoding()), image.data().size()));
  }
  std::memcpy(mat.data, image.data().data(), image.data().size());  // little-endian uint16 too
  if (type == CV_8UC3) cv::cvtColor(mat, mat, cv::COLOR_RGB2BGR);
  return mat;
}

absl::Status WritePng(const std::filesystem::path& path, const v1::Image& image) {
  absl::StatusOr<cv::Mat> mat = ImageToMat(image);
  if (!mat.ok()) return mat.status();
  bool written = false;
  try {
    written = cv::imwrite(path.string(), *mat);
  } catch (const cv::Exception& e) {
    return absl::InternalError(absl::StrCat("cannot write ", path.string(), ": ", e.what()));
  }
  if (!written) return absl::InternalError(absl::StrCat("cannot write ", path.string()));
  return absl::OkStatus();
}

absl::Status WriteRgbPng(const std::filesystem::path& path, const cv::Mat& rgb) {
  cv::Mat bgr;
  cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
  bool written = false;
  try {
    written = cv::imwrite(path.string(), bgr);
  } catch (const cv::Exception& e) {
    return absl::InternalError(absl::StrCat("cannot write ", path.string(), ": ", e.what()));
  }
  if (!written) return absl::InternalError(absl::StrCat("cannot write ", path.string()));
  return absl::OkStatus();
}

absl::StatusOr<v1::ImageSource> MakeImageSource(const std::string& frame, const std::string& file,
                                                const std::string& frame_flag,
                                                const std::string& file_flag) {
  if (frame.empty() == file.empty()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "give exactly one of --", frame_flag, "=scenes/ID/frames/N and --", file_flag, "=FILE"));
  }
  v1::ImageSource source;
  if (!frame.empty()) {
    source.set_frame(absl::StartsWith(frame, "scenes/") ? frame : absl::StrCat("scenes/", frame));
    return source;
  }
  absl::StatusOr<v1::Image> image = ReadRgbImage(file);
  if (!image.ok()) return image.status();
  *source.mutable_image() = std::move(*image);
  return source;
}

std::string DescribeSource(const v1::ImageSource& source, const std::string& file) {
  return source.has_image() ? file : source.frame();
}

}  // namespace don::client
