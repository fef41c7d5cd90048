#include "server/scene_import.h"

#include <cmath>
#include <cstring>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/common/status_macros.h"
#include "opencv2/imgcodecs.hpp"
#include "opencv2/imgproc.hpp"
#include "server/job_queue.h"
#include "server/log.h"
#include "server/proto_convert.h"
#include "server/resource_names.h"

namespace don::server {
namespace {

constexpr int kMinSide = 16, kMaxSide = 4096;

absl::Status CheckSize(int got_width, int got_height, int width, int height,
                       const std::string& field) {
  if (got_width != width || got_height != height) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "%s: image is %dx%d; the camera's images are %dx%d", field, got_width, got_height, width,
        height));
  }
  return absl::OkStatus();
}

// Decodes a PNG whose declared size is checked first (so a huge PNG is never decoded).
absl::StatusOr<cv::Mat> DecodePng(const v1::Image& image, int width, int height,
                                  const std::string& field) {
  DON_RETURN_IF_ERROR(CheckSize(image.width(), image.height(), width, height, field));
  if (image.data().empty()) return absl::InvalidArgumentError(absl::StrCat(field, ".data is empty"));
  const cv::Mat bytes(1, static_cast<int>(image.data().size()), CV_8UC1,
                      const_cast<char*>(image.data().data()));
  cv::Mat decoded;
  try {
    decoded = cv::imdecode(bytes, cv::IMREAD_UNCHANGED);
  } catch (const cv::Exception& e) {
    return absl::InvalidArgumentError(absl::StrCat(field, ".data is not a PNG: ", e.what()));
  }
  if (decoded.empty()) {
    return absl::InvalidArgumentError(absl::StrCat(field, ".data is not a readable PNG"));
  }
  DON_RETURN_IF_ERROR(CheckSize(decoded.cols, decoded.rows, width, height,
                                absl::StrCat(field, " (decoded PNG)")));
  return decoded;
}

}  // namespace

absl::StatusOr<geometry::PinholeCamera> CameraFromProto(const v1::CameraIntrinsics& camera,
                                                        const std::string& field) {
  if (camera.width() < kMinSide || camera.width() > kMaxSide || camera.height() < kMinSide ||
      camera.height() > kMaxSide) {
    return absl::InvalidArgumentError(
        absl::StrFormat("%s: image size %dx%d; width and height must be in [%d, %d]", field,
                        camera.width(), camera.height(), kMinSide, kMaxSide));
  }
  for (double value : {camera.fx(), camera.fy(), camera.cx(), camera.cy()}) {
    if (!std::isfinite(value)) {
      return absl::InvalidArgumentError(absl::StrCat(field, ": a non-finite intrinsic"));
    }
  }
  if (!(camera.fx() > 0 && camera.fy() > 0)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "%s: focal lengths fx=%g fy=%g; both must be > 0 (pixels)", field, camera.fx(),
        camera.fy()));
  }
  if (camera.cx() < 0 || camera.cx() > camera.width() || camera.cy() < 0 ||
      camera.cy() > camera.height()) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "%s: principal point (%g, %g) outside the %dx%d image", field, camera.cx(), camera.cy(),
        camera.width(), camera.height()));
  }
  if (camera.distortion_size() != 0 && camera.distortion_size() != 5) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "%s.distortion has %d values; give none or 5 (k1, k2, p1, p2, k3)", field,
        camera.distortion_size()));
  }
  geometry::PinholeCamera::Options options;
  options.fx = camera.fx();
  options.fy = camera.fy();
  options.cx = camera.cx();
  options.cy = camera.cy();
  options.width = camera.width();
  options.height = camera.height();
  if (camera.distortion_size() == 5) {
    options.distortion = {camera.distortion(0), camera.distortion(1), camera.distortion(2),
                          camera.distortion(3), camera.distortion(4)};
  }
  absl::StatusOr<geometry::PinholeCamera> made = geometry::PinholeCamera::Create(options);
  if (!made.ok()) {
    return absl::InvalidArgumentError(absl::StrCat(field, ": ", made.status().message()));
  }
  return made;
}

absl::StatusOr<cv::Mat> DecodeRgb(const v1::Image& image, int width, int height,
                                  const std::string& field) {
  if (image.encoding() == v1::Image::ENCODING_RGB8) {
    DON_RETURN_IF_ERROR(CheckSize(image.width(), image.height(), width, height, field));
    return RgbImageFromProto(image, field);
  }
  if (image.encoding() != v1::Image::ENCODING_PNG) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "%s.encoding is %s; ENCODING_RGB8 or ENCODING_PNG is required", field,
        v1::Image::Encoding_Name(image.encoding())));
  }
  DON_ASSIGN_OR_RETURN(cv::Mat decoded, DecodePng(image, width, height, field));
  if (decoded.type() != CV_8UC3) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "%s: the PNG has %d channel(s) of %d bits; an 8-bit RGB PNG is required", field,
        decoded.channels(), decoded.depth() == CV_16U ? 16 : 8));
  }
  cv::Mat rgb;
  cv::cvtColor(decoded, rgb, cv::COLOR_BGR2RGB);  // OpenCV decodes to BGR
  return rgb;
}

absl::StatusOr<cv::Mat> DecodeDepth(const v1::Image& image, int width, int height,
                                    const std::string& field) {
  if (image.encoding() == v1::Image::ENCODING_DEPTH16_MM) {
    DON_RETURN_IF_ERROR(CheckSize(image.width(), image.height(), width, height, field));
    const size_t expected = static_cast<size_t>(width) * height * 2;
    if (image.data().size() != expected) {
      return absl::InvalidArgumentError(
          absl::StrFormat("%s.data has %d bytes; a %dx%d DEPTH16_MM image has %d", field,
                          image.data().size(), width, height, expected));
    }
    static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__, "uint16 depth is little-endian");
    cv::Mat depth(height, width, CV_16UC1);
    std::memcpy(depth.data, image.data().data(), expected);
    return depth;
  }
  if (image.encoding() != v1::Image::ENCODING_PNG) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "%s.encoding is %s; ENCODING_DEPTH16_MM or ENCODING_PNG is required", field,
        v1::Image::Encoding_Name(image.encoding())));
  }
  DON_ASSIGN_OR_RETURN(cv::Mat decoded, DecodePng(image, width, height, field));
  if (decoded.type() != CV_16UC1) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "%s: the PNG has %d channel(s) of %d bits; a 16-bit single-channel PNG (mm) is required",
        field, decoded.channels(), decoded.depth() == CV_16U ? 16 : 8));
  }
  return decoded;
}

absl::StatusOr<std::unique_ptr<SceneImport>> SceneImport::Begin(
    SceneStore* scenes, const v1::ImportSceneHeader& header) {
  if (header.request_id().size() > 128) {
    return absl::InvalidArgumentError("header.request_id has more than 128 characters");
  }
  if (!header.has_camera()) {
    return absl::InvalidArgumentError("header.camera is required (the camera's intrinsics)");
  }
  DON_ASSIGN_OR_RETURN(const geometry::PinholeCamera camera,
                       CameraFromProto(header.camera(), "header.camera"));
  const std::string id = NewId();
  DON_ASSIGN_OR_RETURN(const std::filesystem::path staging, scenes->MakeStagingDir(id));
  absl::StatusOr<scene::SceneLog> log = scene::SceneLog::Create(staging, camera);
  if (!log.ok()) {
    scenes->DiscardStaging(id);
    return log.status();
  }
  return std::unique_ptr<SceneImport>(
      new SceneImport(scenes, id, header.request_id(), *std::move(log)));
}

SceneImport::~SceneImport() {
  if (!committed_) scenes_->DiscardStaging(id_);
}

absl::Status SceneImport::AddFrame(const v1::ImportFrame& frame) {
  const std::string field = absl::StrCat("frames[", next_index_, "]");
  if (next_index_ >= kMaxImportFrames) {
    return absl::InvalidArgumentError(
        absl::StrFormat("%s: an import holds at most %d frames", field, kMaxImportFrames));
  }
  const int width = log_.camera().width(), height = log_.camera().height();
  DON_ASSIGN_OR_RETURN(const cv::Mat rgb,
                       DecodeRgb(frame.rgb(), width, height, absl::StrCat(field, ".rgb")));
  DON_ASSIGN_OR_RETURN(const cv::Mat depth,
                       DecodeDepth(frame.depth(), width, height, absl::StrCat(field, ".depth")));
  DON_ASSIGN_OR_RETURN(const geometry::RigidTransform X_WC,
                       PoseFromProto(frame.has_x_wc() ? &frame.x_wc() : nullptr,
                                     absl::StrCat(field, ".X_WC")));
  if (frame.timestamp_ns() < 0) {
    return absl::InvalidArgumentError(absl::StrCat(field, ".timestamp_ns is negative"));
  }
  DON_RETURN_IF_ERROR(log_.WriteFrame(next_index_, rgb, depth, X_WC, frame.timestamp_ns()));
  ++next_index_;
  return absl::OkStatus();
}

absl::StatusOr<SceneRecord> SceneImport::Finish() {
  if (next_index_ == 0) {
    return absl::InvalidArgumentError("frames: the upload has no frame; send at least one");
  }
  DON_RETURN_IF_ERROR(log_.Flush());
  SceneRecord record;
  record.id = id_;
  record.request_id = request_id_;
  record.frame_count = next_index_;
  record.create_time_ns = NowNs();
  DON_RETURN_IF_ERROR(scenes_->Commit(record));
  committed_ = true;
  LogEvent("scene_imported", {{"scene", MakeName("scenes", id_)},
                              {"frames", absl::StrCat(next_index_)},
                              {"camera", log_.camera().DebugString()}});
  return record;
}

}  // namespace don::server
