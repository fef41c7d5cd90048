#include "server/grasping_service.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <optional>
#include <random>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/common/openmp_pool.h"
#include "core/common/status_macros.h"
#include "core/grasp/descriptor_matcher.h"
#include "core/grasp/grasp_pipeline.h"
#include "core/grasp/grasp_trial.h"
#include "core/sim_robot/sim_trial.h"
#include "core/grasp/viewpoint_ring.h"
#include "core/model/model_folder.h"
#include "core/model/reference_views.h"
#include "core/scene/scene_log.h"
#include "server/descriptor_service.h"
#include "server/log.h"
#include "server/model_names.h"
#include "server/model_service.h"
#include "server/pagination.h"
#include "server/proto_convert.h"
#include "server/resource_names.h"
#include "server/status_mapping.h"

namespace don::server {
namespace {

constexpr int kMaxDisplayName = 256;
constexpr int kMaxRequestId = 128;

void VectorToProto(const Eigen::Vector3d& p, v1::Vector3* proto) {
  proto->set_x(p.x());
  proto->set_y(p.y());
  proto->set_z(p.z());
}

// A model the grasping calls may use, with what they need of it.
struct ServableModel {
  ModelRecord record;
  std::shared_ptr<const LoadedModel> model;
  model::ModelFolder folder;  // the training width and the calibrated threshold

  model::DescribeFunction Describe() const {
    return [model = model](const cv::Mat& rgb) { return model->Compute(rgb); };
  }
  int image_width() const {
    return folder.image_width > 0 ? folder.image_width : record.image_width;
  }
};

absl::StatusOr<ServableModel> ResolveModel(const std::string& name, const std::string& field,
                                           ModelStore& models, JobQueue& queue,
                                           ModelRegistry& registry) {
  ServableModel servable;
  DON_ASSIGN_OR_RETURN(servable.record, ResolveServableModel(models, queue, name, field));
  const std::string& id = servable.record.id;
  DON_ASSIGN_OR_RETURN(const std::filesystem::path dir, models.ModelDir(id));
  absl::StatusOr<model::ModelFolder> folder = model::ReadModelFolder(dir);
  if (!folder.ok()) {
    return absl::Status(folder.status().code(),
                        absl::StrCat(field, ": ", name, ": ", folder.status().message()));
  }
  servable.folder = *std::move(folder);
  absl::StatusOr<std::shared_ptr<const LoadedModel>> loaded = registry.Get(id);
  if (!loaded.ok()) {
    return absl::Status(loaded.status().code(),
                        absl::StrCat(field, ": ", name, ": ", loaded.status().message()));
  }
  servable.model = *std::move(loaded);
  return servable;
}

absl::Status CheckRequestId(const std::string& request_id) {
  if (request_id.size() > kMaxRequestId) {
    return absl::InvalidArgumentError(
        absl::StrFormat("request_id has %d characters; at most %d", request_id.size(),
                        kMaxRequestId));
  }
  return absl::OkStatus();
}

v1::GraspPointResponse::Outcome OutcomeToProto(grasp::GraspPointResult result) {
  switch (result) {
    case grasp::GraspPointResult::kMatchFound:
      return v1::GraspPointResponse::OUTCOME_MATCH_FOUND;
    case grasp::GraspPointResult::kNoMatch:
      return v1::GraspPointResponse::OUTCOME_NO_MATCH;
    case grasp::GraspPointResult::kDepthInvalid:
      return v1::GraspPointResponse::OUTCOME_DEPTH_INVALID;
    case grasp::GraspPointResult::kNoGrasp:
      return v1::GraspPointResponse::OUTCOME_NO_GRASP;
  }
  DON_CHECK(false);  // every GraspPointResult is mapped above
  return v1::GraspPointResponse::OUTCOME_UNSPECIFIED;
}

void OutcomeToProto(const grasp::GraspPointOutcome& outcome, v1::GraspPointResponse* response) {
  response->set_outcome(OutcomeToProto(outcome.result));
  response->set_detail(outcome.detail);
  for (const grasp::ViewMatch& view : outcome.views) {
    v1::ViewMatch* proto = response->add_views();
    PoseToProto(view.X_WC, proto->mutable_x_wc());
    proto->set_u(view.match.uv.x());
    proto->set_v(view.match.uv.y());
    proto->set_distance(static_cast<float>(view.match.distance));
    proto->set_accepted(view.accepted);
    if (view.voted_uv) {
      proto->set_voted(true);
      proto->set_voted_u(view.voted_uv->x());
      proto->set_voted_v(view.voted_uv->y());
    }
    if (view.p_W_depth) {
      proto->set_has_depth(true);
      VectorToProto(*view.p_W_depth, proto->mutable_p_w_depth());
    }
    proto->set_depth_detail(view.depth_detail);
    // The view's observation in the triangulation input, if it had one.
    const int observation = view.observation;
    if (outcome.point && observation >= 0) {
      const auto& inliers = outcome.point->inlier_views;
      proto->set_inlier(std::binary_search(inliers.begin(), inliers.end(), observation));
      if (observation < static_cast<int>(outcome.point->reprojection_error_px.size())) {
        proto->set_reprojection_error_px(outcome.point->reprojection_error_px[observation]);
      }
    }
  }
  if (outcome.point) {
    v1::LocatedPoint* point = response->mutable_point();
    // The point the grasp was planned at: the triangulated one, unless the closer look moved it.
    VectorToProto(outcome.p_W, point->mutable_p_w());
    point->set_std_dev_m(outcome.point->std_dev_m);
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) point->add_covariance_w(outcome.point->covariance_W(r, c));
    }
    point->set_inlier_views(static_cast<int>(outcome.point->inlier_views.size()));
    point->set_outlier_views(static_cast<int>(outcome.point->outlier_views.size()));
  }
  if (outcome.plan) {
    v1::PlannedGrasp* grasp = response->mutable_grasp();
    PoseToProto(outcome.plan->X_WG, grasp->mutable_x_wg());
    PoseToProto(outcome.plan->X_WG_pregrasp, grasp->mutable_x_wg_pregrasp());
    grasp->set_approach_distance_m(outcome.plan->approach_distance_m);
    grasp->set_width_m(outcome.plan->best.width_m);
    VectorToProto(outcome.plan->best.contact_a_W, grasp->mutable_contact_a_w());
    VectorToProto(outcome.plan->best.contact_b_W, grasp->mutable_contact_b_w());
    grasp->set_antipodal_deg(outcome.plan->best.antipodal_deg);
    grasp->set_target_distance_m(outcome.plan->best.target_distance_m);
    grasp->set_feasible_candidates(static_cast<int>(outcome.plan->feasible.size()));
  }
  response->set_executed(outcome.executed);
  const auto execution_to_proto = [](const robot::GraspOutcome& grasp,
                                      v1::GraspExecution* execution) {
    execution->set_contact(grasp.contact);
    execution->set_held(grasp.held);
    execution->set_width_m(grasp.width_m);
    VectorToProto(grasp.contact_midpoint_W, execution->mutable_contact_midpoint_w());
    execution->set_object_name(grasp.object_name);
    execution->set_detail(grasp.detail);
  };
  if (outcome.executed) execution_to_proto(outcome.grasp, response->mutable_execution());
  for (const grasp::GraspAttempt& attempt : outcome.attempts) {
    v1::GraspAttempt* proto = response->add_attempts();
    proto->set_candidate(attempt.candidate);
    PoseToProto(attempt.X_WG, proto->mutable_x_wg());
    execution_to_proto(attempt.grasp, proto->mutable_execution());
    proto->set_scan(attempt.scan);
    VectorToProto(attempt.p_W, proto->mutable_p_w());
  }
  response->set_rescans(outcome.rescans);
  response->set_retry_detail(outcome.retry_detail);
  for (const auto& point : outcome.points_without_grasp) {
    v1::PointWithoutGrasp* proto = response->add_points_without_grasp();
    VectorToProto(point.p_W, proto->mutable_p_w());
    proto->set_detail(point.detail);
  }
  if (outcome.closer) {
    v1::CloserView* closer = response->mutable_closer();
    PoseToProto(outcome.closer->X_WC, closer->mutable_x_wc());
    closer->set_u(outcome.closer->match.uv.x());
    closer->set_v(outcome.closer->match.uv.y());
    closer->set_distance(static_cast<float>(outcome.closer->match.distance));
    if (outcome.closer->p_W_depth) {
      closer->set_has_depth(true);
      VectorToProto(*outcome.closer->p_W_depth, closer->mutable_p_w_depth());
    }
    closer->set_used(outcome.closer->used);
    VectorToProto(outcome.closer->p_W_before, closer->mutable_p_w_before());
    closer->set_detail(outcome.closer->detail);
  }
  v1::GraspPointLatency* latency = response->mutable_latency();
  latency->set_capture_s(outcome.latency.capture_s);
  latency->set_inference_s(outcome.latency.inference_s);
  latency->set_matching_s(outcome.latency.matching_s);
  latency->set_triangulation_s(outcome.latency.triangulation_s);
  latency->set_planning_s(outcome.latency.planning_s);
  latency->set_execution_s(outcome.latency.execution_s);
  latency->set_rescan_s(outcome.latency.rescan_s);
}

constexpr int kDefaultReferenceViews = 8;
constexpr int kMaxReferenceViews = 64;

// The reference descriptor: averaged over the reference scene's views of the clicked point for
// a stored frame (model::SceneReferenceDescriptor), the image's own for an uploaded one.
absl::StatusOr<model::MultiViewReference> ReferenceDescriptor(
    const v1::SetReferenceRequest& request, SceneStore& scenes, const ServableModel& model,
    const cv::Mat& rgb) {
  const int max_views = request.max_views() == 0 ? kDefaultReferenceViews : request.max_views();
  if (request.image().source_case() == v1::ImageSource::kFrame) {
    // The frame resolved already (ResolveImageSource); its scene opens.
    DON_ASSIGN_OR_RETURN(const auto frame, ParseFrameName(request.image().frame(), "image.frame"));
    DON_ASSIGN_OR_RETURN(const auto dir, scenes.SceneDir(frame.first));
    DON_ASSIGN_OR_RETURN(const scene::SceneLog log, scene::SceneLog::Open(dir));
    model::ReferenceViewsOptions options;
    options.max_views = max_views;
    return model::SceneReferenceDescriptor(
        log, frame.second, cv::Point(request.u(), request.v()),
        model::DescribeSceneFrames(log, model.Describe(), model.image_width()), options);
  }
  model::MultiViewReference single;
  DON_ASSIGN_OR_RETURN(single.descriptor,
                       model::ReferenceDescriptorAt(model.Describe(), rgb, model.image_width(),
                                                    request.u(), request.v()));
  single.used.push_back({0, Eigen::Vector2d(request.u(), request.v())});
  single.visible = 1;
  single.single_view_reason = "an uploaded image (no depth or camera pose)";
  return single;
}

// The reference image in the response (not in the store) when the request asks for it.
absl::Status MaybeReturnImage(const v1::SetReferenceRequest& request, const cv::Mat& rgb,
                              v1::Reference* response) {
  if (!request.return_image()) return absl::OkStatus();
  return ImageToProto(rgb, response->mutable_image());
}

// GraspPointRequest.look_closer as pipeline options: zero fields take the defaults; the ranges
// are checked in core (grasp::ValidateGraspPipelineOptions), whose messages name the fields as
// the request does (look_closer.distance_m).
absl::StatusOr<grasp::LookCloserOptions> LookCloserFromProto(const v1::LookCloser& proto) {
  grasp::LookCloserOptions options;
  options.enabled = proto.enabled();
  const auto take = [](double value, double* out) {
    if (value != 0) *out = value;  // 0: the default
  };
  take(proto.distance_m(), &options.distance_m);
  take(proto.search_radius_m(), &options.search_radius_m);
  take(proto.min_elevation_deg(), &options.min_elevation_deg);
  take(proto.max_move_m(), &options.max_move_m);
  switch (proto.mode()) {
    case v1::LookCloser::MODE_UNSPECIFIED:
    case v1::LookCloser::MODE_REPLACE:
      options.mode = grasp::LookCloserOptions::Mode::kReplace;
      break;
    case v1::LookCloser::MODE_MEAN:
      options.mode = grasp::LookCloserOptions::Mode::kMean;
      break;
    case v1::LookCloser::MODE_LOCATE_ONLY:
      options.mode = grasp::LookCloserOptions::Mode::kLocateOnly;
      break;
    default:
      return absl::InvalidArgumentError(
          absl::StrFormat("look_closer.mode is %d; it must be one of LookCloser.Mode",
                          static_cast<int>(proto.mode())));
  }
  options.fuse = proto.fuse();
  return options;
}

void SimulatedTrialToProto(uint32_t seed, const grasp::GraspTrialResult& trial,
                           v1::SimulatedTrialResult* proto) {
  proto->set_seed(seed);
  proto->set_object(trial.arrangement.description);
  VectorToProto(trial.arrangement.truth.p_W_true, proto->mutable_p_w_true());
  const grasp::TrialScore& score = trial.score;
  if (score.point_error_m) proto->set_point_error_m(*score.point_error_m);
  if (score.final_attempt && score.final_attempt->grasp_error_m) {
    proto->set_grasp_error_m(*score.final_attempt->grasp_error_m);
  }
  proto->set_success_radius_m(grasp::kTrialSuccessRadiusM);
  proto->set_success(score.success);
  proto->set_tight_success_radius_m(grasp::kTrialTightSuccessRadiusM);
  proto->set_tight_success(score.tight_success);
  proto->set_wrong_object(score.wrong_object);
  proto->set_first_attempt_success(score.first_attempt_success);
}

}  // namespace

// ----------------------------------------------------------------------------------------------
// References.

absl::Status GraspingServiceImpl::DoSetReference(const v1::SetReferenceRequest& request,
                                                 v1::Reference* response) {
  DON_RETURN_IF_ERROR(CheckRequestId(request.request_id()));
  if (request.display_name().size() > kMaxDisplayName) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "display_name has %d characters; at most %d", request.display_name().size(),
        kMaxDisplayName));
  }
  DON_ASSIGN_OR_RETURN(const ServableModel model,
                       ResolveModel(request.model(), "model", *models_, *queue_, *registry_));
  DON_RETURN_IF_ERROR(CheckUploadedImagePixels(request.image(), model.image_width(),
                                               options_.max_image_pixels_factor, "image"));
  DON_ASSIGN_OR_RETURN(const cv::Mat rgb, ResolveImageSource(*scenes_, request.image(), "image"));
  if (request.u() < 0 || request.u() >= rgb.cols || request.v() < 0 || request.v() >= rgb.rows) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "u, v: pixel (%d, %d) outside the %dx%d reference image (u in [0, %d), v in [0, %d))",
        request.u(), request.v(), rgb.cols, rgb.rows, rgb.cols, rgb.rows));
  }
  v1::Reference reference;
  reference.set_model(MakeName("models", model.record.id));  // resolved: labels may move later
  if (request.image().source_case() == v1::ImageSource::kFrame) {
    reference.set_frame(request.image().frame());
  }
  reference.set_u(request.u());
  reference.set_v(request.v());
  reference.set_image_width(rgb.cols);
  reference.set_image_height(rgb.rows);
  reference.set_request_id(request.request_id());
  reference.set_display_name(request.display_name());
  if (request.max_views() < 0 || request.max_views() > kMaxReferenceViews) {
    return absl::InvalidArgumentError(
        absl::StrFormat("max_views is %d; it must be in 0..%d (0: %d)", request.max_views(),
                        kMaxReferenceViews, kDefaultReferenceViews));
  }
  reference.set_max_views(request.max_views() == 0 ? kDefaultReferenceViews
                                                   : request.max_views());
  // A retry returns the stored reference without computing again.
  if (std::optional<v1::Reference> earlier = references_->FindByRequestId(request.request_id());
      earlier && ReferenceStore::SameRequest(*earlier, reference)) {
    *response = *earlier;
    return MaybeReturnImage(request, rgb, response);
  }
  DON_ASSIGN_OR_RETURN(const model::MultiViewReference averaged,
                       ReferenceDescriptor(request, *scenes_, model, rgb));
  reference.set_views_averaged(static_cast<int32_t>(averaged.used.size()));
  reference.set_single_view_reason(averaged.single_view_reason);
  FloatVectorToTensor(averaged.descriptor, reference.mutable_reference_descriptor());
  DON_ASSIGN_OR_RETURN(*response, references_->Add(std::move(reference)));
  DON_RETURN_IF_ERROR(MaybeReturnImage(request, rgb, response));
  LogEvent("reference_set", {{"reference", response->name()},
                             {"model", response->model()},
                             {"frame", response->frame()},
                             {"pixel", absl::StrFormat("%d,%d", response->u(), response->v())}});
  return absl::OkStatus();
}

grpc::Status GraspingServiceImpl::SetReference(grpc::ServerContext*,
                                               const v1::SetReferenceRequest* request,
                                               v1::Reference* response) {
  return ToGrpcStatus(DoSetReference(*request, response));
}

grpc::Status GraspingServiceImpl::GetReference(grpc::ServerContext*,
                                               const v1::GetReferenceRequest* request,
                                               v1::Reference* response) {
  absl::StatusOr<std::string> id = ParseName(request->name(), "references", "name");
  if (!id.ok()) return ToGrpcStatus(id.status());
  absl::StatusOr<v1::Reference> reference = references_->Get(*id);
  if (!reference.ok()) return ToGrpcStatus(reference.status());
  *response = *std::move(reference);
  return grpc::Status::OK;
}

grpc::Status GraspingServiceImpl::ListReferences(grpc::ServerContext*,
                                                 const v1::ListReferencesRequest* request,
                                                 v1::ListReferencesResponse* response) {
  absl::StatusOr<PageRequest> page = ParsePageRequest(request->page_size(), request->page_token());
  if (!page.ok()) return ToGrpcStatus(page.status());
  std::string model_filter = request->model();
  if (!model_filter.empty()) {
    // References hold resolved ids; a name or label filters by what it resolves to now. An id
    // that no longer resolves (a deleted model) still filters its references.
    absl::StatusOr<ModelRecord> record =
        ResolveServableModel(*models_, *queue_, model_filter, "model");
    if (record.ok()) {
      model_filter = MakeName("models", record->id);
    } else {
      absl::StatusOr<ModelReference> parsed = ParseModelReference(model_filter, "model");
      if (!parsed.ok()) return ToGrpcStatus(parsed.status());
      if (parsed->kind != ModelReference::Kind::kIdOrName) return ToGrpcStatus(record.status());
    }
  }
  auto references = references_->List(page->before_sequence, page->limit + 1, model_filter);
  const bool more = static_cast<int>(references.size()) > page->limit;
  if (more) references.resize(page->limit);
  for (auto& [sequence, reference] : references) *response->add_references() = reference;
  if (more) response->set_next_page_token(NextPageToken(references.back().first));
  return grpc::Status::OK;
}

grpc::Status GraspingServiceImpl::DeleteReference(grpc::ServerContext*,
                                                  const v1::DeleteReferenceRequest* request,
                                                  v1::DeleteReferenceResponse*) {
  absl::StatusOr<std::string> id = ParseName(request->name(), "references", "name");
  if (!id.ok()) return ToGrpcStatus(id.status());
  absl::Status deleted = references_->Delete(*id);
  if (deleted.ok()) LogEvent("reference_deleted", {{"reference", request->name()}});
  return ToGrpcStatus(deleted);
}

// ----------------------------------------------------------------------------------------------
// GraspPoint.

bool GraspingServiceImpl::Remembered(const v1::GraspPointRequest& request,
                                     v1::GraspPointResponse* response, absl::Status* status) {
  if (request.request_id().empty()) return false;
  v1::GraspPointRequest params = request;
  params.clear_request_id();
  std::lock_guard<std::mutex> lock(results_mutex_);
  auto it = results_.find(request.request_id());
  if (it == results_.end()) return false;
  if (it->second.first != params.SerializeAsString()) {
    *status = absl::AlreadyExistsError(absl::StrCat(
        "request_id \"", request.request_id(),
        "\" was already used for a GraspPoint with other parameters; use a new request_id"));
  } else {
    *response = it->second.second;
    *status = absl::OkStatus();
  }
  return true;
}

void GraspingServiceImpl::Remember(const v1::GraspPointRequest& request,
                                   const v1::GraspPointResponse& response) {
  if (request.request_id().empty() || options_.remembered_results <= 0) return;
  v1::GraspPointRequest params = request;
  params.clear_request_id();
  std::lock_guard<std::mutex> lock(results_mutex_);
  if (results_.count(request.request_id()) == 0) result_order_.push_back(request.request_id());
  results_[request.request_id()] = {params.SerializeAsString(), response};
  while (static_cast<int>(result_order_.size()) > options_.remembered_results) {
    results_.erase(result_order_.front());
    result_order_.pop_front();
  }
}

absl::StatusOr<grasp::GraspPipelineOptions> GraspingServiceImpl::PipelineOptions(
    const v1::GraspPointRequest& request, const v1::Reference& reference,
    const model::ModelFolder& folder) const {
  grasp::ViewpointRingOptions ring = options_.viewpoints;
  if (request.viewpoint_count() != 0) ring.count = request.viewpoint_count();
  grasp::GraspPipelineOptions options;
  DON_ASSIGN_OR_RETURN(options.viewpoints_X_WC, grasp::ViewpointRing(ring));
  options.match_threshold = request.match_threshold() != 0 ? request.match_threshold()
                                                           : folder.DefaultMatchThreshold();
  if (options.match_threshold == 0) {
    return absl::FailedPreconditionError(absl::StrCat(
        "match_threshold: ", reference.model(),
        " has no match_threshold (descriptor_stats.yaml); give match_threshold in the request"));
  }
  if (request.min_agreeing_views() != 0) {
    options.min_agreeing_views = request.min_agreeing_views();
  }
  options.execute = request.execute();
  if (request.max_attempts() != 0) options.max_attempts = request.max_attempts();
  options.retry_rescan = request.retry_rescan();
  options.search_min_height_m = request.search_min_height_m();  // 0: off, as core's default
  if (request.alternative_points() != 0) {
    if (request.alternative_points() < -1 || request.alternative_points() > 8) {
      return absl::InvalidArgumentError(absl::StrCat(
          "alternative_points is ", request.alternative_points(),
          "; it must be -1 (none), 0 (the default, 1) or 1..8"));
    }
    options.alternative_points = std::max(0, request.alternative_points());
  }
  DON_ASSIGN_OR_RETURN(options.look_closer, LookCloserFromProto(request.look_closer()));
  DON_RETURN_IF_ERROR(grasp::ValidateGraspPipelineOptions(options));
  return options;
}

absl::StatusOr<std::optional<grasp::TrialSetup>> GraspingServiceImpl::SimulatedTrialSetup(
    const v1::GraspPointRequest& request, const v1::Reference& reference,
    uint32_t* trial_seed) {
  if (!request.has_simulated_trial()) return std::optional<grasp::TrialSetup>();
  DON_RETURN_IF_ERROR(CheckSimulatedTrialDeformation(request.simulated_trial().deformation()));
  DON_ASSIGN_OR_RETURN(const grasp::ClickedPoint clicked, ClickedPointOf(reference));
  if (simulated_trials_.robot() == nullptr) {
    DON_ASSIGN_OR_RETURN(const robot::RobotStatus status, owner_->robot().Status());
    return absl::FailedPreconditionError(absl::StrCat(
        "simulated_trial: the robot backend is \"", status.backend,
        "\"; simulated trials need the simulated robot (don_server --robot=sim)"));
  }
  *trial_seed = request.simulated_trial().seed() != 0 ? request.simulated_trial().seed()
                                                      : std::random_device{}() | 1u;
  const v1::SimulatedTrial& proto = request.simulated_trial();
  SimulatedTrials::Request trial;
  trial.seed = *trial_seed;
  trial.deformation = proto.deformation();
  trial.keypoint = proto.keypoint();
  trial.trial_object = proto.trial_object();
  trial.distractors.assign(proto.distractors().begin(), proto.distractors().end());
  DON_ASSIGN_OR_RETURN(grasp::TrialSetup setup, simulated_trials_.Setup(clicked, trial));
  return std::optional<grasp::TrialSetup>(std::move(setup));
}

absl::Status GraspingServiceImpl::DoGraspPoint(const v1::GraspPointRequest& request,
                                               v1::GraspPointResponse* response) {
  const auto start = std::chrono::steady_clock::now();
  DON_RETURN_IF_ERROR(CheckRequestId(request.request_id()));
  // Inputs first, then the model, then the robot: nothing moves for a request that cannot run.
  DON_ASSIGN_OR_RETURN(const std::string reference_id,
                       ParseName(request.reference(), "references", "reference"));
  absl::StatusOr<v1::Reference> reference = references_->Get(reference_id);
  if (!reference.ok()) {
    return absl::Status(reference.status().code(),
                        absl::StrCat("reference: ", reference.status().message()));
  }
  DON_ASSIGN_OR_RETURN(const ServableModel model,
                       ResolveModel(reference->model(), "reference.model", *models_, *queue_,
                                    *registry_));
  DON_ASSIGN_OR_RETURN(const grasp::GraspPipelineOptions pipeline_options,
                       PipelineOptions(request, *reference, model.folder));
  DON_ASSIGN_OR_RETURN(const grasp::GraspPipeline pipeline,
                       grasp::GraspPipeline::Create(pipeline_options));
  DON_ASSIGN_OR_RETURN(std::vector<float> descriptor,
                       FloatVectorFromTensor(reference->reference_descriptor(),
                                             "reference.reference_descriptor"));
  if (static_cast<int>(descriptor.size()) != model.record.descriptor_dim) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "reference: %s holds a %d-dimensional descriptor but %s has descriptor_dim %d",
        reference->name(), descriptor.size(), reference->model(), model.record.descriptor_dim));
  }
  uint32_t trial_seed = 0;
  DON_ASSIGN_OR_RETURN(const std::optional<grasp::TrialSetup> trial_setup,
                       SimulatedTrialSetup(request, *reference, &trial_seed));

  DON_ASSIGN_OR_RETURN(const robot::RobotStatus robot_status, owner_->robot().Status());
  if (robot_status.estopped) {
    return absl::FailedPreconditionError(
        "robot is e-stopped; RobotService.Reset clears the latch before GraspPoint can move it");
  }
  DON_ASSIGN_OR_RETURN(RobotOwner::Lease lease, owner_->TryAcquire("interactive"));
  if (!trial_setup && simulated_trials_.TableIsEmpty()) {
    return absl::FailedPreconditionError(
        "the simulated table is empty, so there is nothing to find: ask for a simulated trial, "
        "which places the reference's object first (GraspPointRequest.simulated_trial; donctl "
        "grasp point REFERENCE --sim-trial), or collect a scene, whose last arrangement stays "
        "on the table");
  }

  std::vector<cv::Mat> images;
  const grasp::Matcher model_matcher =
      grasp::MakeDescriptorMatcher(model.Describe(), model.image_width(), std::move(descriptor));
  const grasp::Matcher matcher = [&](const cv::Mat& rgb, const cv::Mat& search_mask) {
    if (request.return_images()) images.push_back(rgb.clone());
    return model_matcher(rgb, search_mask);
  };
  std::optional<grasp::GraspTrialResult> trial;
  grasp::GraspPointOutcome run_outcome;
  absl::Status ran = absl::OkStatus();
  // The views' forward passes and the planner's smoothing and normals (PCL) start an OpenMP
  // pool: it ends with the call instead of slowing a training job (core/common/openmp_pool.h).
  common::RunReleasingOpenMpPool([&] {
    if (trial_setup) {
      robot::SimRobot* sim_robot = simulated_trials_.robot();
      DON_CHECK(static_cast<robot::Robot*>(sim_robot) == &lease.robot());
      absl::StatusOr<grasp::GraspTrialResult> ran_trial =
          grasp::RunGraspTrial(*sim_robot, pipeline, matcher, *trial_setup);
      if (ran_trial.ok()) {
        trial = std::move(*ran_trial);
      } else {
        ran = ran_trial.status();
      }
    } else {
      absl::StatusOr<grasp::GraspPointOutcome> outcome = pipeline.Run(lease.robot(), matcher);
      if (outcome.ok()) {
        run_outcome = std::move(*outcome);
      } else {
        ran = outcome.status();
      }
    }
  });
  DON_RETURN_IF_ERROR(ran);
  const grasp::GraspPointOutcome& outcome = trial ? trial->outcome : run_outcome;

  response->set_reference(reference->name());
  response->set_model(reference->model());
  response->set_match_threshold(pipeline_options.match_threshold);
  response->set_request_id(request.request_id());
  OutcomeToProto(outcome, response);
  if (trial) SimulatedTrialToProto(trial_seed, *trial, response->mutable_simulated_trial());
  for (size_t i = 0; i < images.size() && i < static_cast<size_t>(response->views_size()); ++i) {
    DON_RETURN_IF_ERROR(ImageToProto(images[i], response->mutable_views(i)->mutable_rgb()));
  }
  response->mutable_latency()->set_total_s(
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
  if (options_.on_latency) options_.on_latency(response->latency());
  LogEvent("grasp_point",
           {{"reference", reference->name()},
            {"model", reference->model()},
            {"outcome", v1::GraspPointResponse::Outcome_Name(response->outcome())},
            {"views", absl::StrCat(response->views_size())},
            {"executed", outcome.executed ? "true" : "false"},
            {"held", outcome.executed && outcome.grasp.held ? "true" : "false"},
            {"attempts", absl::StrCat(outcome.attempts.size())},
            {"rescans", absl::StrCat(outcome.rescans)},
            {"simulated_trial", trial ? (trial->score.success ? "success" : "failed") : ""},
            {"seconds", absl::StrFormat("%.2f", response->latency().total_s())}});
  return absl::OkStatus();
}

absl::StatusOr<grasp::ClickedPoint> GraspingServiceImpl::ClickedPointOf(
    const v1::Reference& reference) {
  if (reference.frame().empty()) {
    return absl::FailedPreconditionError(absl::StrCat(
        "simulated_trial: ", reference.name(),
        " was picked in an uploaded image; a simulated trial needs a reference picked in a "
        "stored frame of a simulated scene (its ground truth locates the point)"));
  }
  DON_ASSIGN_OR_RETURN(const auto frame, ParseFrameName(reference.frame(), "reference.frame"));
  absl::StatusOr<std::filesystem::path> dir = scenes_->SceneDir(frame.first);
  if (!dir.ok()) {
    return absl::FailedPreconditionError(absl::StrCat(
        "simulated_trial: the reference's scene ", reference.frame(), " is gone: ",
        dir.status().message()));
  }
  absl::StatusOr<grasp::ClickedPoint> point =
      grasp::ClickedPointFromGroundTruth(*dir, frame.second, reference.u(), reference.v());
  if (!point.ok()) {
    return absl::Status(point.status().code(),
                        absl::StrCat("simulated_trial: ", reference.frame(), ": ",
                                     point.status().message()));
  }
  return point;
}

grpc::Status GraspingServiceImpl::GraspPoint(grpc::ServerContext*,
                                             const v1::GraspPointRequest* request,
                                             v1::GraspPointResponse* response) {
  absl::Status status;
  if (Remembered(*request, response, &status)) return ToGrpcStatus(status);
  status = DoGraspPoint(*request, response);
  if (status.ok()) Remember(*request, *response);
  return ToGrpcStatus(status);
}

}  // namespace don::server
