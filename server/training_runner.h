#pragma once
// The TrainModel job: trains a descriptor model on stored scenes with core's training::Train,
// writing into the model store's training folder, and commits the model when it succeeds.
//
// Runs in the "training" lane of the job queue, never on the robot lane, and takes no lock an
// interactive call needs (its progress writes to the database are single short statements).
// Resumable: a stop by a server shutdown (or a crash) leaves the training folder and its
// checkpoint; the job is queued again and training::Train, called with the same output folder,
// resumes from the checkpoint. A cancel or a failure discards the folder. Every step records
// progress (JobContext::ReportProgress, whose CANCELLED makes the progress callback return false,
// so Train checkpoints and stops) and the job's TrainingResult (latest TrainingProgress).
//
// Thread-safe (one instance serves every training worker).

#include <filesystem>
#include <functional>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/training/trainer.h"
#include "proto/don/v1/training.pb.h"
#include "server/job_queue.h"
#include "server/model_store.h"
#include "server/scene_store.h"

namespace don::server {

inline constexpr char kTrainModelJobType[] = "train_model";

/// The core options of a training request: the preset (core/training/presets.h) with the
/// request's overrides applied, the scenes resolved to their folders, writing to `output_dir`.
/// INVALID_ARGUMENT naming the field (preset, overrides.*, scenes[i] malformed), NOT_FOUND for
/// an unknown scene, FAILED_PRECONDITION for a scene without masks (not processed).
absl::StatusOr<training::TrainerOptions> TrainerOptionsFor(const v1::SubmitTrainingRequest& request,
                                                           SceneStore& scenes,
                                                           const std::filesystem::path& output_dir,
                                                           int torch_threads,
                                                           const std::string& device = "cpu");

class TrainingRunner {
 public:
  /// The stores must outlive the runner. `torch_threads`: LibTorch intra-op threads; `device`:
  /// where training runs (model::ModelConfig::device).
  TrainingRunner(SceneStore* scenes, ModelStore* models, int torch_threads,
                 std::string device = "cpu")
      : scenes_(scenes), models_(models), torch_threads_(torch_threads), device_(std::move(device)) {}

  /// Checks a request before it is queued (as TrainerOptionsFor).
  absl::Status Validate(const v1::SubmitTrainingRequest& request) const;

  /// The job handler (params: SubmitTrainingRequest as JSON, without request_id).
  absl::Status Run(JobContext& context);

  /// Called on the training thread with each step's progress and the job's id (e.g. for
  /// metrics). Set before jobs run; it must be thread-safe when several jobs train at once.
  using ProgressObserver =
      std::function<void(const std::string& job_id, const training::TrainingProgress& progress)>;
  void set_progress_observer(ProgressObserver observer) { observer_ = std::move(observer); }

 private:
  ProgressObserver observer_;
  SceneStore* scenes_;
  ModelStore* models_;
  int torch_threads_;
  std::string device_;
};

}  // namespace don::server
