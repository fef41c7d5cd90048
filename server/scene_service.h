#pragma once
// don.v1.SceneService: scene collection (a robot job), import (a client stream, SceneImport),
// processing (a processing-lane job, SceneProcessingRunner) and the stored scenes.

#include "proto/don/v1/scenes.grpc.pb.h"
#include "server/job_queue.h"
#include "server/scene_collector.h"
#include "server/scene_store.h"

namespace don::server {

class SceneServiceImpl final : public v1::SceneService::Service {
 public:
  /// All pointers must outlive the service; `collector` null when the robot backend cannot
  /// collect (CollectScenes then answers FAILED_PRECONDITION).
  SceneServiceImpl(JobQueue* queue, SceneStore* scenes, const SceneCollector* collector)
      : queue_(queue), scenes_(scenes), collector_(collector) {}

  grpc::Status CollectScenes(grpc::ServerContext*, const v1::CollectScenesRequest* request,
                             v1::Job* response) override;
  grpc::Status ImportScene(grpc::ServerContext* context,
                           grpc::ServerReader<v1::ImportSceneRequest>* reader,
                           v1::Scene* response) override;
  grpc::Status ProcessScene(grpc::ServerContext*, const v1::ProcessSceneRequest* request,
                            v1::Job* response) override;
  grpc::Status ListScenes(grpc::ServerContext*, const v1::ListScenesRequest* request,
                          v1::ListScenesResponse* response) override;
  grpc::Status GetScene(grpc::ServerContext*, const v1::GetSceneRequest* request,
                        v1::Scene* response) override;
  grpc::Status DeleteScene(grpc::ServerContext*, const v1::DeleteSceneRequest* request,
                           v1::DeleteSceneResponse* response) override;
  grpc::Status ListSceneFrames(grpc::ServerContext*, const v1::ListSceneFramesRequest* request,
                               v1::ListSceneFramesResponse* response) override;

 private:
  absl::Status Import(grpc::ServerContext* context,
                      grpc::ServerReader<v1::ImportSceneRequest>* reader, v1::Scene* response);
  absl::Status ListFrames(const v1::ListSceneFramesRequest& request,
                          v1::ListSceneFramesResponse* response) const;
  absl::Status FillScene(const SceneRecord& record, bool read_log, v1::Scene* scene) const;

  JobQueue* queue_;
  SceneStore* scenes_;
  const SceneCollector* collector_;
};

}  // namespace don::server
