#pragma once
// SceneService.ImportScene: a scene captured with the client's own camera, streamed in as a
// header (camera intrinsics) and frames (RGB, raw depth, X_WC), written through core's
// scene::SceneLog into a SceneStore staging folder and committed as `scenes/{id}` when the
// stream ends (SceneImport::Finish). Destroying an unfinished import discards its staging
// folder, so a failed upload leaves nothing behind.
//
// The scene id is the server's (NewId), so nothing a client sends becomes a path.
// Images: RGB8 / DEPTH16_MM raw rows, or PNG (ENCODING_PNG), checked against the camera's size
// before anything is written. Poses: unit quaternions (PoseFromProto). Frame indices are the
// upload order, 0, 1, ...
//
// Not thread-safe (one per stream).

#include <memory>
#include <optional>
#include <string>

#include "absl/status/statusor.h"
#include "core/scene/scene_log.h"
#include "opencv2/core.hpp"
#include "proto/don/v1/scenes.pb.h"
#include "server/scene_store.h"

namespace don::server {

/// At most this many frames per import.
inline constexpr int kMaxImportFrames = 20000;

/// The camera of an import header. INVALID_ARGUMENT naming `field` ("header.camera").
absl::StatusOr<geometry::PinholeCamera> CameraFromProto(const v1::CameraIntrinsics& camera,
                                                        const std::string& field);

/// An ENCODING_RGB8 or ENCODING_PNG colour image of exactly width x height, as CV_8UC3 RGB.
absl::StatusOr<cv::Mat> DecodeRgb(const v1::Image& image, int width, int height,
                                  const std::string& field);
/// An ENCODING_DEPTH16_MM or ENCODING_PNG (16-bit, 1 channel) depth image of exactly
/// width x height, as CV_16UC1 millimetres.
absl::StatusOr<cv::Mat> DecodeDepth(const v1::Image& image, int width, int height,
                                    const std::string& field);

class SceneImport {
 public:
  /// Starts an import from its header: validates it and creates the staging scene.
  static absl::StatusOr<std::unique_ptr<SceneImport>> Begin(SceneStore* scenes,
                                                           const v1::ImportSceneHeader& header);
  ~SceneImport();

  /// Validates and writes the next frame. Errors name "frames[i]...".
  absl::Status AddFrame(const v1::ImportFrame& frame);
  /// Writes pose_data.yaml and commits the scene; returns its record. INVALID_ARGUMENT if no
  /// frame was added.
  absl::StatusOr<SceneRecord> Finish();

  int frames() const { return next_index_; }

 private:
  SceneImport(SceneStore* scenes, std::string id, std::string request_id, scene::SceneLog log)
      : scenes_(scenes), id_(std::move(id)), request_id_(std::move(request_id)),
        log_(std::move(log)) {}

  SceneStore* scenes_;
  std::string id_;
  std::string request_id_;
  scene::SceneLog log_;
  int next_index_ = 0;
  bool committed_ = false;
};

}  // namespace don::server
