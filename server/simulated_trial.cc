#include "server/simulated_trial.h"

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "core/common/status_macros.h"
#include "core/sim/keypoints.h"

namespace don::server {
namespace {

// `status` with its message prefixed by the request field it concerns.
absl::Status Named(const absl::Status& status, const std::string& field) {
  return absl::Status(status.code(),
                      absl::StrCat("simulated_trial.", field, ": ", status.message()));
}

}  // namespace

bool SimulatedTrials::TableIsEmpty() const {
  return robot_ != nullptr && robot_->world().objects().empty();
}

absl::Status CheckSimulatedTrialDeformation(double deformation) {
  grasp::TrialSetup setup;
  setup.deformation = deformation;
  const absl::Status status = grasp::ValidateTrialSetup(setup);
  if (status.ok()) return status;
  return absl::Status(status.code(), absl::StrCat("simulated_trial.", status.message()));
}

absl::StatusOr<grasp::TrialSetup> SimulatedTrials::Setup(const grasp::ClickedPoint& clicked,
                                                         const Request& request) {
  DON_RETURN_IF_ERROR(CheckSimulatedTrialDeformation(request.deformation));
  if (!request.trial_object.empty() && request.keypoint.empty()) {
    return absl::InvalidArgumentError(
        "simulated_trial.trial_object needs simulated_trial.keypoint: on another object, the "
        "target is its keypoint of that name");
  }
  std::lock_guard<std::mutex> lock(mutex_);
  if (!library_) {
    DON_ASSIGN_OR_RETURN(sim::ObjectLibrary library, sim::ObjectLibrary::Create());
    library_.emplace(std::move(library));
  }
  // The placed object first, so that core's errors below concern the keypoint.
  std::vector<std::string> trial_objects;
  if (!request.trial_object.empty()) {
    const auto loaded = library_->Load(request.trial_object);
    if (!loaded.ok()) return Named(loaded.status(), "trial_object");
    if (!sim::HasKeypoints(request.trial_object)) {
      return absl::InvalidArgumentError(
          absl::StrCat("simulated_trial.trial_object: '", request.trial_object,
                       "' has no keypoints (objects with them: ",
                       absl::StrJoin(sim::ObjectsWithKeypoints(), ", "), ")"));
    }
    trial_objects.push_back(request.trial_object);
  }
  absl::StatusOr<std::vector<grasp::TrialObject>> targets =
      grasp::TrialTargets(*library_, clicked, request.keypoint, trial_objects);
  if (!targets.ok() && request.keypoint.empty()) {  // the reference's own object
    return absl::Status(targets.status().code(),
                        absl::StrCat("simulated_trial: ", targets.status().message()));
  }
  if (!targets.ok()) {  // a keypoint the placed object lacks: the request's mistake
    return Named(absl::IsNotFound(targets.status())
                     ? absl::InvalidArgumentError(targets.status().message())
                     : targets.status(),
                 "keypoint");
  }
  grasp::TrialSetup setup;
  setup.target = targets->front();
  setup.deformation = request.deformation;
  setup.seed = request.seed;
  for (const std::string& name : request.distractors) {
    const auto distractor = library_->Load(name);
    if (!distractor.ok()) return Named(distractor.status(), "distractors");
    setup.distractors.push_back(*distractor);
  }
  const absl::Status valid = grasp::ValidateTrialSetup(setup);  // "distractors lists ..."
  if (!valid.ok())
    return absl::Status(valid.code(), absl::StrCat("simulated_trial.", valid.message()));
  return setup;
}

}  // namespace don::server
