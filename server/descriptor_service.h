#pragma once
// don.v1.DescriptorService: descriptor images and best-match search with a trained model.
//
// Interactive: runs on gRPC's request threads, with models from the ModelRegistry; it shares no
// lock with training jobs (those run on the job queue's training workers), so these calls never
// wait behind training. Input checks name the request field at fault.

#include <string>

#include "absl/status/statusor.h"
#include "opencv2/core.hpp"
#include "proto/don/v1/descriptors.grpc.pb.h"
#include "server/model_registry.h"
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

class DescriptorServiceImpl final : public v1::DescriptorService::Service {
 public:
  /// All pointers must outlive the service. `max_message_bytes`: the server's send limit, which
  /// a descriptor image must fit (RESOURCE_EXHAUSTED otherwise).
  DescriptorServiceImpl(ModelRegistry* registry, SceneStore* scenes, int64_t max_message_bytes)
      : registry_(registry), scenes_(scenes), max_message_bytes_(max_message_bytes) {}

  grpc::Status ComputeDescriptors(grpc::ServerContext*,
                                  const v1::ComputeDescriptorsRequest* request,
                                  v1::ComputeDescriptorsResponse* response) override;
  grpc::Status FindBestMatch(grpc::ServerContext*, const v1::FindBestMatchRequest* request,
                             v1::FindBestMatchResponse* response) override;

 private:
  /// The model of request field `field` ("model": "models/{id}").
  absl::StatusOr<std::shared_ptr<const LoadedModel>> Model(const std::string& name) const;
  absl::StatusOr<cv::Mat> ResolveImage(const v1::ImageSource& source,
                                       const std::string& field) const {
    return ResolveImageSource(*scenes_, source, field);
  }
  absl::Status CheckFits(const cv::Mat& rgb, int descriptor_dim, const std::string& field) const;

  ModelRegistry* registry_;
  SceneStore* scenes_;
  int64_t max_message_bytes_;
};


}  // namespace don::server
