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
// Data-parallel jobs (SubmitTrainingRequest.world_size = N > 1, shared PostgreSQL queue only).
// The server that claims the train_model job runs rank 0: it picks a free port on its
// advertise host, queues N-1 rank jobs (kTrainingRankJobType: the training job's id, the rank
// and the rendezvous HOST:PORT) and trains as rank 0, hosting the rendezvous (TCPStore) there.
// Any server's training lane claims the rank jobs (before other training jobs: JobTypeOptions::
// claim_first) and trains as that rank with the same options, reading the scenes from the
// shared data root; only rank 0 writes checkpoints and the model (training/distributed.h).
// Failure: a rank that dies fails rank 0's next collective (at once for a closed connection,
// after collective_timeout_s for a hung rank); rank 0 then ends the rank jobs of that attempt
// (CANCELLED; a rank job is never resumed: one left by a dead server ends INTERRUPTED) and
// starts new ones, resuming from its last checkpoint, up to kMaxRankRestarts times per run,
// after which the job FAILS. If rank 0's server dies, its ranks fail at their next collective
// and the training job's lease expires: another server re-claims it (JobQueue) and this
// handler, run again, ends any rank jobs left and starts new ones from the checkpoint. A rank
// job whose training job is no longer RUNNING fails at once. Rank 0 ending for any reason
// (success aside) ends its rank jobs, so cancelling the training job cancels them.
//
// Thread-safe (one instance serves every training worker).

#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/training/trainer.h"
#include "proto/don/v1/training.pb.h"
#include "server/job_queue.h"
#include "server/model_store.h"
#include "server/scene_store.h"

namespace don::server {

inline constexpr char kTrainModelJobType[] = "train_model";
/// One rank (1 .. world_size - 1) of a data-parallel train_model job (see the file comment).
inline constexpr char kTrainingRankJobType[] = "training_rank";

/// How often rank 0 of a data-parallel job starts new ranks after a rank failed, per run.
inline constexpr int kMaxRankRestarts = 3;

/// SubmitTrainingRequest.world_size's largest value.
inline constexpr int kMaxWorldSize = 64;

/// The core options of a training request: the preset (core/training/presets.h) with the
/// request's overrides applied, the scenes resolved to their folders, writing to `output_dir`.
/// INVALID_ARGUMENT naming the field (preset, overrides.*, scenes[i] malformed), NOT_FOUND for
/// an unknown scene, FAILED_PRECONDITION for a scene without masks (not processed); world_size
/// and collective_timeout_s are range-checked (INVALID_ARGUMENT naming them). `distributed`:
/// this process's place in a data-parallel run (its timeout_s is replaced by the request's);
/// the default is one process. `output_dir` may be empty for a rank other than 0.
/// initial_model ("models/{id}", as ResolveInitialModel leaves it) becomes the options'
/// initial_weights, that model's file in `models`: NOT_FOUND when the store no longer has it,
/// INVALID_ARGUMENT naming initial_model when its backbone or descriptor dimension is not the
/// preset's (the trainer checks the decoder when it loads the file).
absl::StatusOr<training::TrainerOptions> TrainerOptionsFor(
    const v1::SubmitTrainingRequest& request, SceneStore& scenes, ModelStore& models,
    const std::filesystem::path& output_dir, int torch_threads, const std::string& device = "cpu",
    const training::DistributedOptions& distributed = {});

class TrainingRunner {
 public:
  /// The stores must outlive the runner. `torch_threads`: LibTorch intra-op threads; `device`:
  /// where training runs (model::ModelConfig::device).
  TrainingRunner(SceneStore* scenes, ModelStore* models, int torch_threads,
                 std::string device = "cpu")
      : scenes_(scenes), models_(models), torch_threads_(torch_threads), device_(std::move(device)) {}

  /// Data-parallel jobs: the queue rank jobs go to (without one, or with one whose store is not
  /// shared, world_size > 1 is FAILED_PRECONDITION) and the host (name or address) other
  /// servers reach this one's rendezvous at. Set before jobs run; the queue must outlive the
  /// runner's jobs.
  /// Whether jobs give way to other processes' load (training/thread_governor.h; default on):
  /// measured on the 2 cores, a cpu-default job at nice +10 beside one busy nice-0 process ran
  /// 0.17 steps/s on its two threads, 6.3 with this (9.4 quiet either way).
  void set_adaptive_threads(bool on) { adaptive_threads_ = on; }
  void set_distributed(JobQueue* queue, std::string advertise_host) {
    queue_ = queue;
    advertise_host_ = std::move(advertise_host);
  }

  /// The request with initial_model, in any of the four model-name forms (models.proto),
  /// replaced by the id it names now ("models/{id}"), so that the queued job starts from that
  /// model even when a label or name moves on. NOT_FOUND / FAILED_PRECONDITION / INVALID_ARGUMENT
  /// naming initial_model as GetModel's are.
  absl::StatusOr<v1::SubmitTrainingRequest> ResolveInitialModel(
      const v1::SubmitTrainingRequest& request, JobQueue& queue) const;

  /// Checks a request before it is queued (as TrainerOptionsFor, and world_size > 1 needs a
  /// shared queue: FAILED_PRECONDITION naming world_size).
  absl::Status Validate(const v1::SubmitTrainingRequest& request) const;

  /// The train_model job handler (params: SubmitTrainingRequest as JSON, without request_id);
  /// rank 0 of a data-parallel job.
  absl::Status Run(JobContext& context);

  /// The training_rank job handler: one rank other than 0 of a data-parallel job.
  absl::Status RunRank(JobContext& context);

  /// Called on the training thread with each step's progress and the job's id (e.g. for
  /// metrics). Set before jobs run; it must be thread-safe when several jobs train at once.
  using ProgressObserver =
      std::function<void(const std::string& job_id, const training::TrainingProgress& progress)>;
  void set_progress_observer(ProgressObserver observer) { observer_ = std::move(observer); }

 private:
  /// Rank 0 of a world_size-rank run: queues the rank jobs, trains, and on a rank's failure
  /// starts new ranks from the checkpoint (see the file comment). `recorder` reports progress.
  absl::StatusOr<training::TrainingResult> TrainWithRanks(
      JobContext& context, training::TrainerOptions options, int world_size,
      const std::function<bool(const training::TrainingProgress&)>& progress,
      v1::TrainingResult* result, const std::function<void()>& on_restart);
  /// Cancels those of `rank_jobs` (of training job `id`) that have not ended (`why`: for the
  /// log).
  void EndRankJobs(const std::string& id, const std::vector<std::string>& rank_jobs,
                   const std::string& why);
  /// Cancels every queued or running rank job of training job `id` (an earlier run's).
  void EndLeftoverRankJobs(const std::string& id);
  /// "; jobs/X FAILED: why" for each of `rank_jobs` that failed or was never claimed.
  std::string RankJobErrors(const std::vector<std::string>& rank_jobs);

  ProgressObserver observer_;
  JobQueue* queue_ = nullptr;
  std::string advertise_host_ = "127.0.0.1";
  SceneStore* scenes_;
  ModelStore* models_;
  int torch_threads_;
  std::string device_;
  bool adaptive_threads_ = true;
};

}  // namespace don::server
