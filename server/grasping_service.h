#pragma once
// don.v1.GraspingService: reference points (SetReference and friends) and GraspPoint, which
// runs core's grasp::GraspPipeline on the server's robot with a model from the ModelRegistry
// as the matcher.
//
// Interactive: calls run on gRPC's request threads; models come from the ModelRegistry and the
// robot from the RobotOwner (TryAcquire), neither of which training jobs hold, so GraspPoint
// never waits behind training. The robot is exclusive: ABORTED while a job or another call
// holds it; FAILED_PRECONDITION while it is e-stopped (checked before moving; an e-stop during
// the call fails it with the robot's FAILED_PRECONDITION).
//
// Viewpoints: `viewpoint_count` cameras evenly spaced in azimuth on a circle around the
// workspace centre (`GraspingOptions::target_W`), `view_distance_m` away at `view_elevation_rad`
// above the table, looking at a point `look_height_m` above the centre (the views `don grasp`
// uses). Frames: W robot base, C camera (OpenCV), G gripper; metres, radians.
//
// Simulation only: GraspPointRequest.simulated_trial rearranges the simulated robot's world
// before locating and scores the result with ground truth (server/simulated_trial.h).
//
// Thread-safe.

#include <deque>
#include <map>
#include <mutex>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "core/geometry/rigid_transform.h"
#include "opencv2/core.hpp"
#include "proto/don/v1/grasping.grpc.pb.h"
#include "server/job_queue.h"
#include "server/model_registry.h"
#include "server/model_store.h"
#include "server/reference_store.h"
#include "server/robot_owner.h"
#include "server/scene_store.h"
#include "server/simulated_trial.h"

namespace don::server {

struct GraspingOptions {
  Eigen::Vector3d target_W = Eigen::Vector3d(0.6, 0.0, 0.0);  ///< workspace centre, on the table
  double view_distance_m = 0.55;
  double view_elevation_rad = 0.9;
  double look_height_m = 0.05;
  int default_viewpoints = 4;
  int max_viewpoints = 16;
  /// GraspPoint results kept for request_id retries.
  int remembered_results = 256;
};

/// Camera poses X_WC for `count` views around `options.target_W` (see the file comment).
std::vector<geometry::RigidTransform> GraspViewpoints(const GraspingOptions& options, int count);

class GraspingServiceImpl final : public v1::GraspingService::Service {
 public:
  /// All pointers must outlive the service.
  GraspingServiceImpl(const GraspingOptions& options, ModelRegistry* registry, ModelStore* models,
                      JobQueue* queue, SceneStore* scenes, ReferenceStore* references,
                      RobotOwner* owner)
      : options_(options),
        registry_(registry),
        models_(models),
        queue_(queue),
        scenes_(scenes),
        references_(references),
        owner_(owner) {}

  grpc::Status SetReference(grpc::ServerContext*, const v1::SetReferenceRequest* request,
                            v1::Reference* response) override;
  grpc::Status GetReference(grpc::ServerContext*, const v1::GetReferenceRequest* request,
                            v1::Reference* response) override;
  grpc::Status ListReferences(grpc::ServerContext*, const v1::ListReferencesRequest* request,
                              v1::ListReferencesResponse* response) override;
  grpc::Status DeleteReference(grpc::ServerContext*, const v1::DeleteReferenceRequest* request,
                               v1::DeleteReferenceResponse* response) override;
  grpc::Status GraspPoint(grpc::ServerContext*, const v1::GraspPointRequest* request,
                          v1::GraspPointResponse* response) override;

 private:
  absl::Status DoSetReference(const v1::SetReferenceRequest& request, v1::Reference* response);
  absl::Status DoGraspPoint(const v1::GraspPointRequest& request,
                            v1::GraspPointResponse* response);
  /// A remembered result of an earlier GraspPoint with this request_id, if any.
  bool Remembered(const v1::GraspPointRequest& request, v1::GraspPointResponse* response,
                  absl::Status* status);
  void Remember(const v1::GraspPointRequest& request, const v1::GraspPointResponse& response);
  /// Simulation only: the ground truth of the reference's pixel (GraspPointRequest.simulated_trial).
  absl::StatusOr<ClickedPoint> ClickedPointOf(const v1::Reference& reference);

  GraspingOptions options_;
  ModelRegistry* registry_;
  ModelStore* models_;
  JobQueue* queue_;
  SceneStore* scenes_;
  ReferenceStore* references_;
  RobotOwner* owner_;
  SimulatedTrials simulated_trials_;

  std::mutex results_mutex_;
  // request_id -> (request without request_id, serialised; response)
  std::map<std::string, std::pair<std::string, v1::GraspPointResponse>> results_;
  std::deque<std::string> result_order_;  // oldest first
};

}  // namespace don::server
