#pragma once
// don.v1.DescriptorService: descriptor images and best-match search with a trained model.
//
// Interactive: runs on gRPC's request threads, with models from the ModelRegistry; it shares no
// lock with training jobs (those run on the job queue's training workers), so these calls never
// wait behind training. Input checks name the request field at fault.
//
// Images are described at the model's training width by default (core/model/model_resolution.h,
// the one function every front end uses); pixels in requests and responses are the input
// image's. The model folder is read with core/model/model_folder.h, and matches are accepted
// at or below its DefaultMatchThreshold (the rule GraspPoint uses) unless the request gives a
// threshold.

#include <string>

#include "absl/status/statusor.h"
#include "opencv2/core.hpp"
#include "proto/don/v1/descriptors.grpc.pb.h"
#include "core/model/model_resolution.h"
#include "server/job_queue.h"
#include "server/model_registry.h"
#include "server/model_store.h"
#include "server/scene_store.h"

namespace don::server {

/// Parses "scenes/{id}/frames/{index}". INVALID_ARGUMENT naming `field` otherwise.
absl::StatusOr<std::pair<std::string, int>> ParseFrameName(const std::string& name,
                                                           const std::string& field);

/// The RGB image (CV_8UC3, RGB order) an ImageSource names: the uploaded image (checked by
/// RgbImageFromProto) or the stored frame. Errors name `field` (e.g. "targets[1]"):
/// INVALID_ARGUMENT for a malformed or missing source, NOT_FOUND for an unknown scene or frame.
absl::StatusOr<cv::Mat> ResolveImageSource(SceneStore& scenes, const v1::ImageSource& source,
                                           const std::string& field);

/// The pixel cap on uploaded images of every descriptor call (ComputeDescriptors,
/// FindBestMatch, GraspingService.SetReference): INVALID_ARGUMENT naming `field`.image and both
/// pixel counts when `source` uploads an image with more pixels than
/// model::MaxInputPixels(model_width, factor) (core/model/model_resolution.h; `factor` is the
/// server's --max_image_pixels_factor). Reads only the declared width and height, so call it
/// before ResolveImageSource copies, resizes or describes anything. Stored frames (the
/// server's own scenes) and unset sources pass.
absl::Status CheckUploadedImagePixels(const v1::ImageSource& source, int model_width,
                                      double factor, const std::string& field);

class DescriptorServiceImpl final : public v1::DescriptorService::Service {
 public:
  /// All pointers must outlive the service. `max_message_bytes`: the server's send limit, which
  /// a descriptor image must fit (RESOURCE_EXHAUSTED otherwise). `max_image_pixels_factor`:
  /// the upload cap, CheckUploadedImagePixels.
  DescriptorServiceImpl(ModelRegistry* registry, ModelStore* models, JobQueue* queue,
                        SceneStore* scenes, int64_t max_message_bytes,
                        double max_image_pixels_factor)
      : registry_(registry),
        models_(models),
        queue_(queue),
        scenes_(scenes),
        max_message_bytes_(max_message_bytes),
        max_image_pixels_factor_(max_image_pixels_factor) {}

  grpc::Status ComputeDescriptors(grpc::ServerContext*,
                                  const v1::ComputeDescriptorsRequest* request,
                                  v1::ComputeDescriptorsResponse* response) override;
  grpc::Status FindBestMatch(grpc::ServerContext*, const v1::FindBestMatchRequest* request,
                             v1::FindBestMatchResponse* response) override;

 private:
  /// A servable model with what describing and matching need of its folder.
  struct ServedModel {
    std::string name;  ///< "models/{id}", resolved
    std::shared_ptr<const LoadedModel> model;
    int image_width = 0;         ///< training width, pixels (0: unknown; images stay as they are)
    double match_threshold = 0;  ///< ModelFolder::DefaultMatchThreshold; 0 without statistics
  };
  /// The model of request field "model" (any form ResolveServableModel takes).
  absl::StatusOr<ServedModel> Model(const std::string& name) const;
  /// The width the network runs at for `resolution`: the model's, or the image's own for
  /// RESOLUTION_INPUT (0 = the image's own).
  static int DescribeWidth(const ServedModel& model, v1::Resolution resolution) {
    return resolution == v1::RESOLUTION_INPUT ? 0 : model.image_width;
  }
  absl::StatusOr<cv::Mat> ResolveImage(const v1::ImageSource& source,
                                       const std::string& field) const {
    return ResolveImageSource(*scenes_, source, field);
  }
  absl::Status CheckPixels(const ServedModel& model, const v1::ImageSource& source,
                           const std::string& field) const {
    return CheckUploadedImagePixels(source, model.image_width, max_image_pixels_factor_, field);
  }
  absl::Status CheckFits(const cv::Size& size, int descriptor_dim, const std::string& field) const;

  ModelRegistry* registry_;
  ModelStore* models_;
  JobQueue* queue_;
  SceneStore* scenes_;
  int64_t max_message_bytes_;
  double max_image_pixels_factor_;
};

/// The resolution a request asks for: RESOLUTION_MODEL for UNSPECIFIED; INVALID_ARGUMENT naming
/// the field "resolution" for a value the API does not define.
absl::StatusOr<v1::Resolution> ParseResolution(int value);

}  // namespace don::server
