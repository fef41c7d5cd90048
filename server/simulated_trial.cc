#include "server/simulated_trial.h"

#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"

namespace don::server {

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
                                                         uint32_t seed, double deformation) {
  DON_RETURN_IF_ERROR(CheckSimulatedTrialDeformation(deformation));
  std::lock_guard<std::mutex> lock(mutex_);
  if (!library_) {
    DON_ASSIGN_OR_RETURN(sim::ObjectLibrary library, sim::ObjectLibrary::Create());
    library_.emplace(std::move(library));
  }
  grasp::TrialSetup setup;
  DON_ASSIGN_OR_RETURN(const std::shared_ptr<const sim::ObjectModel> model,
                       library_->Load(clicked.object_name));
  setup.target = grasp::TrialObject{model, clicked.p_O};
  setup.deformation = deformation;
  setup.seed = seed;
  return setup;
}

}  // namespace don::server
