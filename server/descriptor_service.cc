#include "server/descriptor_service.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <optional>

#include "absl/strings/escaping.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/common/status_macros.h"
#include "core/model/best_match.h"
#include "core/model/model_folder.h"
#include "core/model/model_resolution.h"
#include "core/scene/scene_log.h"
#include "opencv2/core.hpp"
#include "server/model_service.h"
#include "server/proto_convert.h"
#include "server/resource_names.h"
#include "server/status_mapping.h"

namespace don::server {
namespace {

constexpr int kMaxTargets = 64;

absl::Status WithField(const absl::Status& status, const std::string& field) {
  if (status.ok()) return status;
  return absl::Status(status.code(), absl::StrCat(field, ": ", status.message()));
}

}  // namespace

absl::StatusOr<std::pair<std::string, int>> ParseFrameName(const std::string& name,
                                                           const std::string& field) {
  const std::string marker = "/frames/";
  const size_t at = name.find(marker);
  // The index as the server writes it: decimal digits, no sign, space or leading zero.
  const std::string index_text =
      at == std::string::npos ? std::string() : name.substr(at + marker.size());
  const std::optional<int64_t> index = ParseDecimal(index_text, 9);
  if (name.rfind("scenes/", 0) != 0 || !index || std::to_string(*index) != index_text) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "%s: \"%s\" is not a frame name (\"scenes/{id}/frames/{index}\", the index in decimal "
        "digits without sign, spaces or leading zeros)",
        field, absl::CHexEscape(name)));
  }
  DON_ASSIGN_OR_RETURN(const std::string id, ParseName(name.substr(0, at), "scenes", field));
  return std::make_pair(id, static_cast<int>(*index));
}

absl::StatusOr<v1::Resolution> ParseResolution(int value) {
  switch (value) {
    case v1::RESOLUTION_UNSPECIFIED:
    case v1::RESOLUTION_MODEL:
      return v1::RESOLUTION_MODEL;
    case v1::RESOLUTION_INPUT:
      return v1::RESOLUTION_INPUT;
    default:
      return absl::InvalidArgumentError(absl::StrFormat(
          "resolution: %d is not a Resolution (RESOLUTION_MODEL = 1, RESOLUTION_INPUT = 2)",
          value));
  }
}

absl::StatusOr<DescriptorServiceImpl::ServedModel> DescriptorServiceImpl::Model(
    const std::string& name) const {
  DON_ASSIGN_OR_RETURN(const ModelRecord record,
                       ResolveServableModel(*models_, *queue_, name, "model"));
  const std::string& id = record.id;
  ServedModel served;
  served.name = MakeName("models", id);
  DON_ASSIGN_OR_RETURN(served.model, registry_->Get(id));  // only servable models load
  DON_ASSIGN_OR_RETURN(const std::filesystem::path dir, models_->ModelDir(id));
  absl::StatusOr<model::ModelFolder> folder = model::ReadModelFolder(dir);
  DON_RETURN_IF_ERROR(WithField(folder.status(), "model"));
  served.image_width = folder->image_width;
  served.match_threshold = folder->DefaultMatchThreshold();  // GraspPoint's rule
  return served;
}

absl::StatusOr<cv::Mat> ResolveImageSource(SceneStore& scenes, const v1::ImageSource& source,
                                           const std::string& field) {
  switch (source.source_case()) {
    case v1::ImageSource::kImage:
      return RgbImageFromProto(source.image(), absl::StrCat(field, ".image"));
    case v1::ImageSource::kFrame: {
      const std::string frame_field = absl::StrCat(field, ".frame");
      DON_ASSIGN_OR_RETURN(const auto frame, ParseFrameName(source.frame(), frame_field));
      DON_RETURN_IF_ERROR(WithField(scenes.Get(frame.first).status(), frame_field));
      DON_ASSIGN_OR_RETURN(const auto dir, scenes.SceneDir(frame.first));
      absl::StatusOr<scene::SceneLog> log = scene::SceneLog::Open(dir);
      DON_RETURN_IF_ERROR(WithField(log.status(), frame_field));
      const std::vector<int> indices = log->FrameIndices();
      if (std::find(indices.begin(), indices.end(), frame.second) == indices.end()) {
        return absl::NotFoundError(absl::StrFormat(
            "%s: scenes/%s has no frame %d (%d frames, indices %d..%d)", frame_field, frame.first,
            frame.second, indices.size(), indices.empty() ? 0 : indices.front(),
            indices.empty() ? 0 : indices.back()));
      }
      absl::StatusOr<cv::Mat> rgb = log->ReadRgb(frame.second);
      DON_RETURN_IF_ERROR(WithField(rgb.status(), frame_field));
      return *rgb;
    }
    case v1::ImageSource::SOURCE_NOT_SET:
      break;
  }
  return absl::InvalidArgumentError(
      absl::StrCat(field, " is required: set image (RGB8) or frame (\"scenes/{id}/frames/{n}\")"));
}

absl::Status CheckUploadedImagePixels(const v1::ImageSource& source, int model_width,
                                      double factor, const std::string& field) {
  if (source.source_case() != v1::ImageSource::kImage) return absl::OkStatus();
  const absl::Status checked =
      model::CheckInputPixels(source.image().width(), source.image().height(), model_width,
                              factor, absl::StrCat(field, ".image"));
  if (checked.ok()) return checked;
  return absl::Status(checked.code(),
                      absl::StrCat(checked.message(), " (the server's --max_image_pixels_factor=",
                                   factor, ")"));
}

absl::Status DescriptorServiceImpl::CheckFits(const cv::Size& size, int descriptor_dim,
                                              const std::string& field) const {
  const int64_t bytes = int64_t{size.height} * size.width * descriptor_dim * 4;
  constexpr int64_t kOverheadBytes = 4096;  // the tensor's shape, dtype and framing
  if (bytes + kOverheadBytes > max_message_bytes_) {
    return absl::ResourceExhaustedError(absl::StrFormat(
        "%s: a %dx%d descriptor image with D = %d is %d bytes, above the server's message "
        "limit of %d bytes (--max_message_mb); send a smaller image or use RESOLUTION_MODEL",
        field, size.width, size.height, descriptor_dim, bytes, max_message_bytes_));
  }
  return absl::OkStatus();
}

namespace {

void GeometryToProto(const cv::Size& image, const model::ScaledDescriptors& described,
                     v1::DescriptorGeometry* proto) {
  proto->set_image_width(image.width);
  proto->set_image_height(image.height);
  proto->set_descriptor_width(described.descriptors.cols);
  proto->set_descriptor_height(described.descriptors.rows);
  proto->set_scale(described.scale);
}

}  // namespace

grpc::Status DescriptorServiceImpl::ComputeDescriptors(grpc::ServerContext*,
                                                       const v1::ComputeDescriptorsRequest* request,
                                                       v1::ComputeDescriptorsResponse* response) {
  auto model = Model(request->model());
  if (!model.ok()) return ToGrpcStatus(model.status());
  absl::StatusOr<v1::Resolution> resolution = ParseResolution(request->resolution());
  if (!resolution.ok()) return ToGrpcStatus(resolution.status());
  if (absl::Status pixels = CheckPixels(*model, request->image(), "image"); !pixels.ok()) {
    return ToGrpcStatus(pixels);
  }
  absl::StatusOr<cv::Mat> rgb = ResolveImage(request->image(), "image");
  if (!rgb.ok()) return ToGrpcStatus(rgb.status());
  const int width = DescribeWidth(*model, *resolution);
  if (absl::Status fits = CheckFits(model::DescriptorImageSize(rgb->size(), width),
                                    model->model->config().descriptor_dim, "image");
      !fits.ok()) {
    return ToGrpcStatus(fits);
  }
  const LoadedModel& network = *model->model;
  absl::StatusOr<model::ScaledDescriptors> described = model::DescribeAtModelWidth(
      [&network](const cv::Mat& image) { return network.Compute(image); }, *rgb, width);
  if (!described.ok()) return ToGrpcStatus(described.status());
  response->set_model(model->name);
  DescriptorsToTensor(described->descriptors, response->mutable_descriptors());
  GeometryToProto(rgb->size(), *described, response->mutable_geometry());
  response->set_resolution(*resolution);
  return grpc::Status::OK;
}

grpc::Status DescriptorServiceImpl::FindBestMatch(grpc::ServerContext*,
                                                  const v1::FindBestMatchRequest* request,
                                                  v1::FindBestMatchResponse* response) {
  auto model = Model(request->model());
  if (!model.ok()) return ToGrpcStatus(model.status());
  const int dim = model->model->config().descriptor_dim;
  absl::StatusOr<v1::Resolution> resolution = ParseResolution(request->resolution());
  if (!resolution.ok()) return ToGrpcStatus(resolution.status());
  if (!(std::isfinite(request->match_threshold()) && request->match_threshold() >= 0)) {
    return ToGrpcStatus(absl::InvalidArgumentError(absl::StrFormat(
        "match_threshold is %g; it must be finite and >= 0 (0 = the model's)",
        request->match_threshold())));
  }
  if (request->targets().empty() || request->targets_size() > kMaxTargets) {
    return ToGrpcStatus(absl::InvalidArgumentError(
        absl::StrFormat("targets: %d given; 1..%d target images are required",
                        request->targets_size(), kMaxTargets)));
  }
  // Every input is checked before any network runs, and every upload's size before any
  // image is copied.
  for (int i = 0; i < request->targets_size(); ++i) {
    if (absl::Status pixels =
            CheckPixels(*model, request->targets(i), absl::StrCat("targets[", i, "]"));
        !pixels.ok()) {
      return ToGrpcStatus(pixels);
    }
  }
  if (request->has_reference_pixel()) {
    if (absl::Status pixels =
            CheckPixels(*model, request->reference_pixel().image(), "reference_pixel.image");
        !pixels.ok()) {
      return ToGrpcStatus(pixels);
    }
  }
  std::vector<cv::Mat> targets;
  for (int i = 0; i < request->targets_size(); ++i) {
    absl::StatusOr<cv::Mat> rgb =
        ResolveImage(request->targets(i), absl::StrCat("targets[", i, "]"));
    if (!rgb.ok()) return ToGrpcStatus(rgb.status());
    targets.push_back(std::move(*rgb));
  }
  const LoadedModel& network = *model->model;
  const model::DescribeFunction describe = [&network](const cv::Mat& image) {
    return network.Compute(image);
  };
  const int width = DescribeWidth(*model, *resolution);

  std::vector<float> reference;
  switch (request->reference_case()) {
    case v1::FindBestMatchRequest::kReferencePixel: {
      const v1::ReferencePixel& pixel = request->reference_pixel();
      absl::StatusOr<cv::Mat> rgb = ResolveImage(pixel.image(), "reference_pixel.image");
      if (!rgb.ok()) return ToGrpcStatus(rgb.status());
      if (pixel.u() < 0 || pixel.u() >= rgb->cols || pixel.v() < 0 || pixel.v() >= rgb->rows) {
        return ToGrpcStatus(absl::InvalidArgumentError(absl::StrFormat(
            "reference_pixel: pixel (%d, %d) outside the %dx%d reference image (u in [0, %d), "
            "v in [0, %d))",
            pixel.u(), pixel.v(), rgb->cols, rgb->rows, rgb->cols, rgb->rows)));
      }
      absl::StatusOr<model::ScaledDescriptors> described =
          model::DescribeAtModelWidth(describe, *rgb, width);
      if (!described.ok()) return ToGrpcStatus(described.status());
      // The input pixel's position on the descriptor grid (exactly the pixel at scale 1).
      absl::StatusOr<std::vector<float>> at = model::DescriptorAtFullResolutionPixel(
          described->descriptors, pixel.u(), pixel.v(), described->scale);
      if (!at.ok()) return ToGrpcStatus(at.status());
      reference = std::move(*at);
      GeometryToProto(rgb->size(), *described, response->mutable_reference_geometry());
      break;
    }
    case v1::FindBestMatchRequest::kReferenceDescriptor: {
      absl::StatusOr<std::vector<float>> values =
          FloatVectorFromTensor(request->reference_descriptor(), "reference_descriptor");
      if (!values.ok()) return ToGrpcStatus(values.status());
      if (static_cast<int>(values->size()) != dim) {
        return ToGrpcStatus(absl::InvalidArgumentError(
            absl::StrFormat("reference_descriptor has %d values; %s has descriptor_dim %d",
                            values->size(), request->model(), dim)));
      }
      // Checked here, before any target is described (core's search checks it again).
      if (absl::Status finite = model::CheckDescriptorFinite(*values); !finite.ok()) {
        return ToGrpcStatus(WithField(finite, "reference_descriptor"));
      }
      reference = std::move(*values);
      break;
    }
    case v1::FindBestMatchRequest::REFERENCE_NOT_SET:
      return ToGrpcStatus(absl::InvalidArgumentError(
          "reference is required: set reference_pixel or reference_descriptor"));
  }

  const double threshold =
      request->match_threshold() > 0 ? request->match_threshold() : model->match_threshold;
  for (size_t i = 0; i < targets.size(); ++i) {
    const std::string field = absl::StrCat("targets[", i, "]");
    absl::StatusOr<model::ScaledDescriptors> described =
        model::DescribeAtModelWidth(describe, targets[i], width);
    if (!described.ok()) return ToGrpcStatus(WithField(described.status(), field));
    absl::StatusOr<model::SubpixelMatch> best =
        model::FindSubpixelMatch(described->descriptors, reference, described->scale);
    if (!best.ok()) return ToGrpcStatus(WithField(best.status(), field));
    const cv::Point input = model::InputPixelOfDescriptorPixel(
        best->descriptor_pixel.x, best->descriptor_pixel.y, described->scale, targets[i].size());
    v1::Match* match = response->add_matches();
    match->set_u(input.x);
    match->set_v(input.y);
    match->set_distance(best->distance);
    match->set_u_subpixel(static_cast<float>(best->uv.x));
    match->set_v_subpixel(static_cast<float>(best->uv.y));
    match->set_accepted(threshold > 0 && best->distance <= threshold);
    GeometryToProto(targets[i].size(), *described, match->mutable_geometry());
  }
  response->set_model(model->name);
  for (float value : reference) response->add_reference_descriptor(value);
  response->set_match_threshold(threshold);
  response->set_resolution(*resolution);
  return grpc::Status::OK;
}

}  // namespace don::server
