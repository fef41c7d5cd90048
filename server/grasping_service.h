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
// Viewpoints: grasp::ViewpointRing (`viewpoint_count` cameras around the workspace centre,
// the ring `don grasp` uses). Match threshold: the request's, else the model's default
// (model::ModelFolder::DefaultMatchThreshold, 1.5x its calibrated threshold, as `don grasp`).
// Ranges are checked in core (grasp::ValidateGraspPipelineOptions, grasp::ViewpointRing); this
// service maps the request's fields onto core's options and core's outcome back.
//
// Simulation only: GraspPointRequest.simulated_trial rearranges the simulated robot's world
// before locating and scores the result with ground truth: core's grasp::RunGraspTrial, the
// trial `don grasp` runs (server/simulated_trial.h holds the seam to the simulated robot).
// On the simulated robot with an empty table, a GraspPoint without simulated_trial is
// FAILED_PRECONDITION (it could only answer NO_MATCH).
//
// Thread-safe.

#include <deque>
#include <functional>
#include <map>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "core/geometry/rigid_transform.h"
#include "core/grasp/grasp_pipeline.h"
#include "core/sim_robot/sim_trial.h"
#include "core/grasp/viewpoint_ring.h"
#include "core/model/model_folder.h"
#include "core/sim_robot/sim_robot.h"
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
  /// The search views; its target_W is the workspace centre, `count` the default number of
  /// views (GraspPointRequest.viewpoint_count 0).
  grasp::ViewpointRingOptions viewpoints;
  /// GraspPoint results kept for request_id retries.
  int remembered_results = 256;
  /// SetReference's upload cap (server/descriptor_service.h, CheckUploadedImagePixels).
  double max_image_pixels_factor = 4;
  /// Called with the stage times of every GraspPoint that succeeds (metrics); may be empty.
  std::function<void(const v1::GraspPointLatency&)> on_latency;
};

class GraspingServiceImpl final : public v1::GraspingService::Service {
 public:
  /// All pointers must outlive the service. `sim_robot`: owner's robot when it is the
  /// simulated one (simulated trials), else nullptr.
  GraspingServiceImpl(const GraspingOptions& options, ModelRegistry* registry, ModelStore* models,
                      JobQueue* queue, SceneStore* scenes, ReferenceStore* references,
                      RobotOwner* owner, robot::SimRobot* sim_robot)
      : options_(options),
        registry_(registry),
        models_(models),
        queue_(queue),
        scenes_(scenes),
        references_(references),
        owner_(owner),
        simulated_trials_(sim_robot) {}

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
  /// The request's options over core's defaults (the threshold from `folder` unless given).
  absl::StatusOr<grasp::GraspPipelineOptions> PipelineOptions(
      const v1::GraspPointRequest& request, const v1::Reference& reference,
      const model::ModelFolder& folder) const;
  /// Simulation only (GraspPointRequest.simulated_trial): the trial to run, none without one;
  /// sets `trial_seed` to the seed used.
  absl::StatusOr<std::optional<grasp::TrialSetup>> SimulatedTrialSetup(
      const v1::GraspPointRequest& request, const v1::Reference& reference,
      uint32_t* trial_seed);
  /// Simulation only: the ground truth of the reference's pixel.
  absl::StatusOr<grasp::ClickedPoint> ClickedPointOf(const v1::Reference& reference);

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
