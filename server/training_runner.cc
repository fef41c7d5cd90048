#include "server/training_runner.h"

#include <netdb.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>

#include "absl/cleanup/cleanup.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/common/status_macros.h"
#include "core/scene/scene_log.h"
#include "core/training/presets.h"
#include "google/protobuf/struct.pb.h"
#include "google/protobuf/util/json_util.h"
#include "proto/don/v1/jobs.pb.h"
#include "server/log.h"
#include "server/model_names.h"
#include "server/model_service.h"
#include "server/resource_names.h"

namespace don::server {
namespace fs = std::filesystem;
namespace {

absl::Status OutOfRange(const std::string& field, double value, const std::string& range) {
  return absl::InvalidArgumentError(absl::StrFormat(
      "overrides.%s is %g; it must be in %s (0 = the preset's)", field, value, range));
}

absl::Status ApplyOverrides(const v1::TrainingOverrides& o, training::TrainerOptions* options) {
  if (o.steps() != 0) {
    if (o.steps() < 1 || o.steps() > 1000000) return OutOfRange("steps", o.steps(), "[1, 1000000]");
    options->steps = o.steps();
  }
  if (o.image_width() != 0) {
    if (o.image_width() < 16 || o.image_width() > 4096) {
      return OutOfRange("image_width", o.image_width(), "[16, 4096]");
    }
    training::SetTrainingWidth(o.image_width(), options);  // the crop scales with it
  }
  if (o.descriptor_dim() != 0) {
    if (o.descriptor_dim() < 1 || o.descriptor_dim() > 512) {
      return OutOfRange("descriptor_dim", o.descriptor_dim(), "[1, 512]");
    }
    options->model.descriptor_dim = o.descriptor_dim();
  }
  if (!o.backbone().empty()) {
    auto backbone = model::ParseBackbone(o.backbone());
    if (!backbone.ok()) {
      return absl::InvalidArgumentError(
          absl::StrCat("overrides.backbone: \"", o.backbone(), "\" is not resnet18 or resnet34"));
    }
    options->model.backbone = *backbone;
  }
  if (o.pairs_per_step() != 0) {
    if (o.pairs_per_step() < 1 || o.pairs_per_step() > 64) {
      return OutOfRange("pairs_per_step", o.pairs_per_step(), "[1, 64]");
    }
    options->pairs_per_step = o.pairs_per_step();
  }
  if (o.learning_rate() != 0) {
    if (!(o.learning_rate() > 0 && o.learning_rate() <= 1)) {
      return OutOfRange("learning_rate", o.learning_rate(), "(0, 1]");
    }
    options->learning_rate = o.learning_rate();
  }
  if (o.checkpoint_every() != 0) {
    if (o.checkpoint_every() < 1) {
      return OutOfRange("checkpoint_every", o.checkpoint_every(), "[1, steps]");
    }
    options->checkpoint_every = o.checkpoint_every();
  }
  if (o.seed() != 0) options->seed = o.seed();
  if (o.matches_per_pair() != 0) {
    if (o.matches_per_pair() < 1 || o.matches_per_pair() > 1000000) {
      return OutOfRange("matches_per_pair", o.matches_per_pair(), "[1, 1000000]");
    }
    options->matches_per_pair = o.matches_per_pair();
  }
  if (o.min_pair_distance_m() != 0) {
    if (!(o.min_pair_distance_m() > 0 && o.min_pair_distance_m() <= 10)) {
      return OutOfRange("min_pair_distance_m", o.min_pair_distance_m(), "(0, 10]");
    }
    options->dataset.min_pair_distance_m = o.min_pair_distance_m();
  }
  return absl::OkStatus();
}

void ProgressToProto(const training::TrainingProgress& p, v1::TrainingProgress* proto) {
  proto->set_step(p.step);
  proto->set_total_steps(p.total_steps);
  proto->set_loss(p.loss);
  proto->set_match_loss(p.match_loss);
  proto->set_masked_nonmatch_loss(p.masked_nonmatch_loss);
  proto->set_background_nonmatch_loss(p.background_nonmatch_loss);
  proto->set_hard_negative_rate(p.hard_negative_rate);
  proto->set_matches_per_pair(p.matches_per_pair);
  proto->set_steps_per_second(p.steps_per_second);
  proto->set_threads(p.threads);
  proto->set_eta_s(p.eta_seconds);
  proto->set_learning_rate(p.learning_rate);
}

absl::Status SetResult(JobContext& context, const v1::TrainingResult& result) {
  std::string json;
  if (!google::protobuf::util::MessageToJsonString(result, &json).ok()) {
    return absl::InternalError("cannot serialise the training result");
  }
  return context.SetResult(json);
}

constexpr double kDefaultCollectiveTimeoutS = 60;

// The request's world_size and collective timeout, range-checked; *timeout_s: 0 replaced by the
// default.
absl::Status CheckDistributedFields(const v1::SubmitTrainingRequest& request, double* timeout_s) {
  if (request.world_size() < 0 || request.world_size() > kMaxWorldSize) {
    return absl::InvalidArgumentError(
        absl::StrFormat("world_size is %d; it must be in [0, %d] (0 or 1: one process)",
                        request.world_size(), kMaxWorldSize));
  }
  const double timeout = request.collective_timeout_s();
  if (!(timeout >= 0 && timeout <= 3600)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("collective_timeout_s is %g; it must be in (0, 3600] seconds (0: %g)",
                        timeout, kDefaultCollectiveTimeoutS));
  }
  *timeout_s = timeout > 0 ? timeout : kDefaultCollectiveTimeoutS;
  return absl::OkStatus();
}

// "HOST:PORT", IPv6 hosts in brackets (training::ParseRendezvous reads it back).
std::string JoinHostPort(const std::string& host, int port) {
  return host.find(':') != std::string::npos ? absl::StrCat("[", host, "]:", port)
                                             : absl::StrCat(host, ":", port);
}

// A TCP port no socket of this machine is bound to now, in the address family of `host`
// (the rendezvous' TCPStore listens on it on every interface). Another process could take it
// before the store binds it; the store's bind then fails and the ranks start again.
absl::StatusOr<int> FreeTcpPort(const std::string& host) {
  addrinfo hints = {};
  hints.ai_socktype = SOCK_STREAM;
  addrinfo* found = nullptr;
  if (const int error = getaddrinfo(host.c_str(), nullptr, &hints, &found); error != 0) {
    return absl::FailedPreconditionError(
        absl::StrCat("the advertise host \"", host, "\" does not resolve: ", gai_strerror(error)));
  }
  const int family = found->ai_family;
  freeaddrinfo(found);
  const int fd = socket(family, SOCK_STREAM | SOCK_CLOEXEC, 0);
  if (fd < 0) return absl::InternalError("cannot create a socket to find a free port");
  sockaddr_storage address = {};
  socklen_t length = 0;
  if (family == AF_INET6) {
    auto* v6 = reinterpret_cast<sockaddr_in6*>(&address);
    v6->sin6_family = AF_INET6;
    v6->sin6_addr = in6addr_any;
    length = sizeof(sockaddr_in6);
  } else {
    auto* v4 = reinterpret_cast<sockaddr_in*>(&address);
    v4->sin_family = AF_INET;
    v4->sin_addr.s_addr = htonl(INADDR_ANY);
    length = sizeof(sockaddr_in);
  }
  int port = 0;
  if (bind(fd, reinterpret_cast<sockaddr*>(&address), length) == 0 &&
      getsockname(fd, reinterpret_cast<sockaddr*>(&address), &length) == 0) {
    port = family == AF_INET6 ? ntohs(reinterpret_cast<sockaddr_in6*>(&address)->sin6_port)
                              : ntohs(reinterpret_cast<sockaddr_in*>(&address)->sin_port);
  }
  close(fd);
  if (port == 0) return absl::UnavailableError("cannot find a free TCP port for the rendezvous");
  return port;
}

// A rank job's params: which training job, which rank, where rank 0 listens.
struct RankParams {
  std::string training_job;  // id
  int rank = 0;
  int world_size = 0;
  std::string rendezvous;
};

std::string RankParamsJson(const RankParams& params) {
  google::protobuf::Struct json;
  auto& fields = *json.mutable_fields();
  fields["training_job"].set_string_value(MakeName("jobs", params.training_job));
  fields["rank"].set_number_value(params.rank);
  fields["world_size"].set_number_value(params.world_size);
  fields["rendezvous"].set_string_value(params.rendezvous);
  std::string text;
  DON_CHECK(google::protobuf::util::MessageToJsonString(json, &text).ok());
  return text;
}

absl::StatusOr<RankParams> ParseRankParams(const std::string& text) {
  google::protobuf::Struct json;
  if (!google::protobuf::util::JsonStringToMessage(text, &json).ok()) {
    return absl::DataLossError(absl::StrCat("rank job params are not JSON: ", text));
  }
  const auto& fields = json.fields();
  const auto string_field = [&](const char* name) {
    auto found = fields.find(name);
    return found == fields.end() ? std::string() : found->second.string_value();
  };
  const auto int_field = [&](const char* name) {
    auto found = fields.find(name);
    return found == fields.end() ? -1 : static_cast<int>(found->second.number_value());
  };
  RankParams params;
  absl::StatusOr<std::string> id = ParseName(string_field("training_job"), "jobs", "training_job");
  if (!id.ok()) {
    return absl::DataLossError(absl::StrCat("rank job params: ", id.status().message()));
  }
  params.training_job = *id;
  params.rank = int_field("rank");
  params.world_size = int_field("world_size");
  params.rendezvous = string_field("rendezvous");
  if (params.rank < 1 || params.rank >= params.world_size || params.rendezvous.empty()) {
    return absl::DataLossError(absl::StrCat("rank job params without a rank: ", text));
  }
  return params;
}

// Failures of a rank's connections (training/distributed.h): a rank died or hung. Rank 0
// restarts the ranks for these.
bool IsRankFailure(const absl::Status& status) {
  return absl::IsUnavailable(status) || absl::IsDeadlineExceeded(status);
}

// Records each step of a job: its TrainingResult's progress, the job's progress line, and the
// step the run started from. Its call operator is a training::ProgressCallback.
class ProgressRecorder {
 public:
  ProgressRecorder(JobContext& context, v1::TrainingResult* result,
                   std::function<void(const training::TrainingProgress&)> observer)
      : context_(context), result_(result), observer_(std::move(observer)) {}

  bool operator()(const training::TrainingProgress& p) {
    if (first_report_) {
      result_->set_resumed_from_step(p.step - 1);
      first_report_ = false;
    }
    if (observer_) observer_(p);
    ProgressToProto(p, result_->mutable_progress());
    record_error_ = SetResult(context_, *result_);
    if (!record_error_.ok()) return false;
    const absl::Status reported = context_.ReportProgress(
        static_cast<double>(p.step) / std::max(1, p.total_steps),
        absl::StrFormat("%sstep %d/%d: loss %.4f, hard negatives %.3f, %.2f steps/s, ETA %.0f s",
                        prefix_, p.step, p.total_steps, p.loss, p.hard_negative_rate,
                        p.steps_per_second, p.eta_seconds));
    if (!reported.ok() && !absl::IsCancelled(reported)) record_error_ = reported;
    return reported.ok();
  }
  /// A new run of Train starts (the ranks restarted): its first step sets resumed_from_step.
  void Restart() { first_report_ = true; }
  /// Put before each progress message (e.g. "rank 1/2: ").
  void set_prefix(std::string prefix) { prefix_ = std::move(prefix); }
  /// Why recording failed (the callback then stopped training), or OK.
  const absl::Status& record_error() const { return record_error_; }

 private:
  JobContext& context_;
  v1::TrainingResult* result_;
  std::function<void(const training::TrainingProgress&)> observer_;
  bool first_report_ = true;
  std::string prefix_;
  absl::Status record_error_;
};

// initial_model ("models/{id}", resolved at submission by TrainingRunner::ResolveInitialModel)
// as options->initial_weights, checked against the preset's network (see TrainerOptionsFor).
absl::Status SetInitialWeights(const v1::SubmitTrainingRequest& request, ModelStore& models,
                               training::TrainerOptions* options) {
  if (request.initial_model().empty()) return absl::OkStatus();
  DON_ASSIGN_OR_RETURN(const std::string id,
                       ParseName(request.initial_model(), "models", "initial_model"));
  absl::StatusOr<ModelRecord> record = models.Get(id);
  if (!record.ok()) {
    return absl::Status(record.status().code(),
                        absl::StrCat("initial_model: ", request.initial_model(), ": ",
                                     record.status().message()));
  }
  const std::string backbone = model::BackboneName(options->model.backbone);
  if (record->backbone != backbone || record->descriptor_dim != options->model.descriptor_dim) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "initial_model: %s is a %s network with D=%d; preset %s trains %s with D=%d (fine-tune "
        "with the preset it was trained with)",
        request.initial_model(), record->backbone, record->descriptor_dim,
        request.preset().empty() ? "cpu-default" : request.preset(), backbone,
        options->model.descriptor_dim));
  }
  DON_ASSIGN_OR_RETURN(const fs::path dir, models.ModelDir(id));
  options->initial_weights = (dir / "model.pt").string();
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<training::TrainerOptions> TrainerOptionsFor(
    const v1::SubmitTrainingRequest& request, SceneStore& scenes, ModelStore& models,
    const fs::path& output_dir, int torch_threads, const std::string& device,
    const training::DistributedOptions& distributed) {
  if (request.request_id().size() > 128) {
    return absl::InvalidArgumentError("request_id has more than 128 characters");
  }
  double timeout_s = 0;
  DON_RETURN_IF_ERROR(CheckDistributedFields(request, &timeout_s));
  if (!request.model_name().empty()) {
    DON_RETURN_IF_ERROR(ValidateModelName(request.model_name(), "model_name"));
  }
  training::TrainerOptions options;
  DON_RETURN_IF_ERROR(training::ApplyTrainingPreset(request.preset(), &options));
  DON_RETURN_IF_ERROR(ApplyOverrides(request.overrides(), &options));
  if (request.scenes().empty()) {
    return absl::InvalidArgumentError("scenes: at least one scene (\"scenes/{id}\") is required");
  }
  for (int i = 0; i < request.scenes_size(); ++i) {
    const std::string field = absl::StrCat("scenes[", i, "]");
    DON_ASSIGN_OR_RETURN(const std::string id, ParseName(request.scenes(i), "scenes", field));
    absl::StatusOr<SceneRecord> record = scenes.Get(id);
    if (!record.ok()) {
      return absl::Status(record.status().code(),
                          absl::StrCat(field, ": ", record.status().message()));
    }
    DON_ASSIGN_OR_RETURN(const fs::path dir, scenes.SceneDir(id));
    absl::StatusOr<scene::SceneLog> log = scene::SceneLog::Open(dir);
    if (!log.ok()) {
      return absl::DataLossError(
          absl::StrCat(field, ": cannot read ", request.scenes(i), ": ", log.status().message()));
    }
    int masked = 0;
    for (int index : log->FrameIndices()) masked += log->HasMask(index) ? 1 : 0;
    if (masked == 0) {
      return absl::FailedPreconditionError(
          absl::StrCat(field, ": ", request.scenes(i),
                       " has no object masks; process the scene before training on it"));
    }
    options.scenes.push_back(dir);
  }
  if (!request.scene_labels().empty()) {
    if (request.scene_labels_size() != request.scenes_size()) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "scene_labels: %d labels for %d scenes; give one per scene, in the order of scenes",
          request.scene_labels_size(), request.scenes_size()));
    }
    for (int i = 0; i < request.scene_labels_size(); ++i) {
      if (request.scene_labels(i).empty()) {
        return absl::InvalidArgumentError(absl::StrCat("scene_labels[", i, "] is empty"));
      }
      options.dataset.scene_labels.push_back(request.scene_labels(i));
    }
  }
  DON_RETURN_IF_ERROR(SetInitialWeights(request, models, &options));
  options.output_dir = output_dir;
  options.num_threads = std::max(1, torch_threads);
  options.model.num_threads = options.num_threads;
  options.model.device = device;
  options.distributed = distributed;
  options.distributed.timeout_s = timeout_s;
  absl::Status valid = training::ValidateTrainerOptions(options);
  if (!valid.ok()) return absl::InvalidArgumentError(absl::StrCat("overrides: ", valid.message()));
  return options;
}

absl::StatusOr<v1::SubmitTrainingRequest> TrainingRunner::ResolveInitialModel(
    const v1::SubmitTrainingRequest& request, JobQueue& queue) const {
  if (request.initial_model().empty()) return request;
  DON_ASSIGN_OR_RETURN(const ModelRecord record,
                       ResolveServableModel(*models_, queue, request.initial_model(),
                                            "initial_model"));
  v1::SubmitTrainingRequest resolved = request;
  resolved.set_initial_model(MakeName("models", record.id));
  return resolved;
}

absl::Status TrainingRunner::Validate(const v1::SubmitTrainingRequest& request) const {
  DON_RETURN_IF_ERROR(TrainerOptionsFor(request, *scenes_, *models_, "validation-only",
                                        torch_threads_, device_)
                          .status());
  if (request.world_size() > 1 && (queue_ == nullptr || !queue_->shared())) {
    return absl::FailedPreconditionError(absl::StrCat(
        "world_size is ", request.world_size(),
        ": data-parallel training needs the shared PostgreSQL job store (don_server "
        "--job_store=postgresql://...), whose servers claim the ranks; this server's job store "
        "is SQLite (use world_size 0 or 1)"));
  }
  return absl::OkStatus();
}

void TrainingRunner::EndRankJobs(const std::string& id, const std::vector<std::string>& rank_jobs,
                                 const std::string& why) {
  for (const std::string& rank_job : rank_jobs) {
    // A rank job that already ended stays as it is (Cancel refuses it).
    absl::StatusOr<JobRecord> cancelled = queue_->Cancel(rank_job);
    LogEvent("training_rank_ended", {{"job", MakeName("jobs", id)},
                                     {"rank_job", MakeName("jobs", rank_job)},
                                     {"why", why},
                                     {"result", cancelled.ok() ? JobStateName(cancelled->state)
                                                               : cancelled.status().ToString()}});
  }
}

void TrainingRunner::EndLeftoverRankJobs(const std::string& id) {
  std::vector<std::string> leftovers;
  for (JobState state : {JobState::kQueued, JobState::kRunning}) {
    absl::StatusOr<std::vector<JobRecord>> jobs =
        queue_->List(state, 0, 10000, kTrainingRankJobType);
    if (!jobs.ok()) {
      LogEvent("training_ranks_not_ended",
               {{"job", MakeName("jobs", id)}, {"error", jobs.status().ToString()}},
               LogLevel::kWarning);
      continue;
    }
    for (const JobRecord& job : *jobs) {
      absl::StatusOr<RankParams> params = ParseRankParams(job.params);
      if (params.ok() && params->training_job == id) leftovers.push_back(job.id);
    }
  }
  EndRankJobs(id, leftovers, "left by an earlier run of the training job");
}

std::string TrainingRunner::RankJobErrors(const std::vector<std::string>& rank_jobs) {
  std::string errors;
  for (const std::string& rank_job : rank_jobs) {
    absl::StatusOr<JobRecord> job = queue_->Get(rank_job);
    if (!job.ok()) continue;
    if (job->state == JobState::kQueued) {
      absl::StrAppend(&errors, "; ", MakeName("jobs", rank_job),
                      " was never claimed (no free training worker on any server?)");
    } else if (job->error_code != 0 &&
               job->error_code != static_cast<int>(absl::StatusCode::kCancelled)) {
      absl::StrAppend(&errors, "; ", MakeName("jobs", rank_job), " ", JobStateName(job->state),
                      ": ", job->error_message);
    }
  }
  return errors;
}

absl::StatusOr<training::TrainingResult> TrainingRunner::TrainWithRanks(
    JobContext& context, training::TrainerOptions options, int world_size,
    const std::function<bool(const training::TrainingProgress&)>& progress,
    v1::TrainingResult* result, const std::function<void()>& on_restart) {
  const std::string& id = context.id();
  for (int restart = 0;; ++restart) {
    // Rank jobs of an earlier claim of this job (a dead rank 0's); the previous attempt's ended
    // with it.
    if (restart == 0) EndLeftoverRankJobs(id);
    DON_ASSIGN_OR_RETURN(const int port, FreeTcpPort(advertise_host_));
    options.distributed.world_size = world_size;
    options.distributed.rank = 0;
    options.distributed.rendezvous = JoinHostPort(advertise_host_, port);
    result->set_world_size(world_size);
    result->set_rank_restarts(restart);
    result->clear_ranks();
    v1::TrainingRank* rank_zero = result->add_ranks();
    rank_zero->set_rank(0);
    rank_zero->set_job(MakeName("jobs", id));
    rank_zero->set_server(queue_->owner());
    std::vector<std::string> rank_jobs;
    for (int rank = 1; rank < world_size; ++rank) {
      absl::StatusOr<JobRecord> job =
          queue_->Submit(kTrainingRankJobType, "",
                         RankParamsJson({id, rank, world_size, options.distributed.rendezvous}));
      if (!job.ok()) {
        EndRankJobs(id, rank_jobs, "queueing the ranks failed");
        return job.status();
      }
      rank_jobs.push_back(job->id);
      v1::TrainingRank* entry = result->add_ranks();
      entry->set_rank(rank);
      entry->set_job(MakeName("jobs", job->id));
    }
    LogEvent("training_ranks_queued", {{"job", MakeName("jobs", id)},
                                       {"world_size", absl::StrCat(world_size)},
                                       {"rendezvous", options.distributed.rendezvous},
                                       {"restart", absl::StrCat(restart)}});
    // From here every way out but success ends this attempt's rank jobs (only this attempt's:
    // when this server lost the job, another server's run of it has ranks of its own).
    std::string end_why = "training failed";
    absl::Cleanup end_ranks = [&] {
      EndRankJobs(id, rank_jobs, context.stop_requested() ? "the training job stopped" : end_why);
    };
    const double fraction = result->progress().step() / std::max(1.0, 1.0 * options.steps);
    DON_RETURN_IF_ERROR(SetResult(context, *result));
    DON_RETURN_IF_ERROR(context.ReportProgress(
        fraction, absl::StrFormat("waiting for %d ranks at %s (up to %g s)", world_size - 1,
                                  options.distributed.rendezvous, options.distributed.timeout_s)));

    // Each step, while some rank's server is unknown (at most once a second): who claimed it.
    auto next_lookup = std::chrono::steady_clock::now();
    const auto with_servers = [&](const training::TrainingProgress& p) {
      bool unknown = false;
      for (const v1::TrainingRank& rank : result->ranks()) unknown |= rank.server().empty();
      if (unknown && std::chrono::steady_clock::now() >= next_lookup) {
        next_lookup = std::chrono::steady_clock::now() + std::chrono::seconds(1);
        for (int r = 1; r < world_size; ++r) {
          if (!result->ranks(r).server().empty()) continue;
          absl::StatusOr<JobRecord> job = queue_->Get(rank_jobs[r - 1]);
          if (job.ok() && job->state == JobState::kRunning) {
            result->mutable_ranks(r)->set_server(job->owner);
          }
        }
      }
      const bool keep_going = progress(p);
      // Stopping (cancel, shutdown): the ranks' jobs are CANCELLED before rank 0 leaves the
      // group, so that theirs, which fail then, stay CANCELLED.
      if (!keep_going) EndRankJobs(id, rank_jobs, "the training job stopped");
      return keep_going;
    };
    on_restart();
    absl::StatusOr<training::TrainingResult> trained = training::Train(options, with_servers);
    if (trained.ok()) {
      // Every rank took its last step: their jobs end by themselves.
      std::move(end_ranks).Cancel();
      return trained;
    }
    const absl::Status failed = trained.status();
    if (context.stop_requested() || !IsRankFailure(failed) || restart >= kMaxRankRestarts) {
      if (IsRankFailure(failed) && !context.stop_requested()) {
        return absl::Status(
            failed.code(),
            absl::StrCat("a rank failed again after ", restart,
                         " restarts of the ranks: ", failed.message(), RankJobErrors(rank_jobs)));
      }
      return failed;
    }
    end_why = "a rank failed; new ranks start";
    LogEvent("training_rank_failed",
             {{"job", MakeName("jobs", id)},
              {"restart", absl::StrCat(restart + 1)},
              {"error", failed.ToString()}},
             LogLevel::kWarning);
    DON_RETURN_IF_ERROR(context.ReportProgress(
        fraction, absl::StrCat("a rank failed (", failed.message(),
                               "); starting new ranks from the last checkpoint")));
  }
}

absl::Status TrainingRunner::Run(JobContext& context) {
  v1::SubmitTrainingRequest request;
  const auto parsed = google::protobuf::util::JsonStringToMessage(context.params(), &request);
  if (!parsed.ok()) {
    return absl::DataLossError(
        absl::StrCat("job params are not a SubmitTrainingRequest: ", parsed.ToString()));
  }
  const std::string& id = context.id();
  v1::TrainingResult result;
  if (absl::StatusOr<ModelRecord> committed = models_->Get(id); committed.ok()) {
    // Committed by an earlier run that stopped before recording success.
    result.set_model(MakeName("models", id));
    result.set_model_name(committed->model_name);
    result.set_model_version(committed->version);
    return SetResult(context, result);
  }
  DON_ASSIGN_OR_RETURN(const fs::path output_dir, models_->TrainingDir(id));
  absl::StatusOr<training::TrainerOptions> options =
      TrainerOptionsFor(request, *scenes_, *models_, output_dir, torch_threads_, device_);
  if (!options.ok()) {
    models_->DiscardTraining(id);
    return options.status();
  }
  options->adaptive_threads = adaptive_threads_;
  const int world_size = std::max(1, request.world_size());
  if (world_size > 1 && (queue_ == nullptr || !queue_->shared())) {
    models_->DiscardTraining(id);
    return absl::FailedPreconditionError(
        absl::StrCat("world_size is ", world_size,
                     ": data-parallel training needs the shared PostgreSQL job "
                     "store, and this server's is SQLite"));
  }
  DON_RETURN_IF_ERROR(context.ReportProgress(0.0, "loading scenes"));

  ProgressRecorder recorder(context, &result, [&](const training::TrainingProgress& p) {
    if (observer_) observer_(id, p);
  });
  const auto progress = [&](const training::TrainingProgress& p) { return recorder(p); };
  absl::StatusOr<training::TrainingResult> trained =
      world_size > 1 ? TrainWithRanks(context, *options, world_size, progress, &result,
                                      [&] { recorder.Restart(); })
                     : training::Train(*options, progress);
  if (!trained.ok()) {
    if (!context.shutdown_requested()) models_->DiscardTraining(id);
    return recorder.record_error().ok() ? trained.status() : recorder.record_error();
  }

  ModelRecord record;
  record.id = id;
  record.job_id = id;
  for (const std::string& scene : request.scenes()) {
    record.scenes.push_back(scene.substr(std::string("scenes/").size()));
  }
  record.preset = request.preset().empty() ? "cpu-default" : request.preset();
  record.steps = trained->steps;
  record.final_loss = trained->final_loss;
  record.backbone = model::BackboneName(options->model.backbone);
  record.descriptor_dim = options->model.descriptor_dim;
  record.normalize_descriptors = options->model.normalize_descriptors;
  record.image_width = options->dataset.image_width;
  record.image_height = options->dataset.image_height;
  record.create_time_ns = NowNs();
  record.model_name = request.model_name();
  DON_RETURN_IF_ERROR(models_->Commit(record));  // assigns the version
  DON_ASSIGN_OR_RETURN(const ModelRecord committed, models_->Get(id));
  // The checkpoint is only needed to resume; the committed model is final.
  if (auto dir = models_->ModelDir(id); dir.ok()) {
    std::error_code error;
    fs::remove_all(*dir / "checkpoint", error);
  }
  result.set_model(MakeName("models", id));
  result.set_resumed_from_step(trained->resumed_from_step);
  result.set_steps(trained->steps);
  result.set_final_loss(trained->final_loss);
  result.set_seconds(trained->seconds);
  result.set_model_name(committed.model_name);
  result.set_model_version(committed.version);
  LogEvent("model_trained", {{"model", MakeName("models", id)},
                             {"model_name", committed.model_name},
                             {"version", absl::StrCat(committed.version)},
                             {"job", MakeName("jobs", id)},
                             {"steps", absl::StrCat(trained->steps)},
                             {"resumed_from_step", absl::StrCat(trained->resumed_from_step)},
                             {"final_loss", absl::StrFormat("%.5f", trained->final_loss)},
                             {"seconds", absl::StrFormat("%.1f", trained->seconds)}});
  return SetResult(context, result);
}

absl::Status TrainingRunner::RunRank(JobContext& context) {
  DON_ASSIGN_OR_RETURN(const RankParams params, ParseRankParams(context.params()));
  if (queue_ == nullptr) return absl::InternalError("the training runner has no job queue");
  const std::string parent_name = MakeName("jobs", params.training_job);
  DON_ASSIGN_OR_RETURN(const JobRecord parent, queue_->Get(params.training_job));
  if (parent.state != JobState::kRunning) {
    // Its rank 0 stopped (and ends or replaces its ranks): this rank is not needed.
    return absl::FailedPreconditionError(
        absl::StrCat("training job ", parent_name, " is ", JobStateName(parent.state),
                     ", not RUNNING: rank ", params.rank, " of its earlier run is not needed"));
  }
  v1::SubmitTrainingRequest request;
  if (!google::protobuf::util::JsonStringToMessage(parent.params, &request).ok()) {
    return absl::DataLossError(
        absl::StrCat(parent_name, "'s params are not a SubmitTrainingRequest"));
  }
  training::DistributedOptions distributed;
  distributed.world_size = params.world_size;
  distributed.rank = params.rank;
  distributed.rendezvous = params.rendezvous;
  // Same options as rank 0's (the same request on the same shared data root); no output folder.
  DON_ASSIGN_OR_RETURN(
      training::TrainerOptions options,
      TrainerOptionsFor(request, *scenes_, *models_, fs::path(), torch_threads_, device_,
                        distributed));
  options.adaptive_threads = adaptive_threads_;
  v1::TrainingResult result;
  result.set_training_job(parent_name);
  result.set_rank(params.rank);
  result.set_world_size(params.world_size);
  DON_RETURN_IF_ERROR(SetResult(context, result));
  DON_RETURN_IF_ERROR(context.ReportProgress(
      0.0, absl::StrFormat("rank %d/%d of %s: loading scenes, then meeting rank 0 at %s",
                           params.rank, params.world_size, parent_name, params.rendezvous)));
  ProgressRecorder recorder(context, &result, nullptr);
  recorder.set_prefix(
      absl::StrFormat("rank %d/%d of %s: ", params.rank, params.world_size, parent_name));
  absl::StatusOr<training::TrainingResult> trained =
      training::Train(options, [&](const training::TrainingProgress& p) { return recorder(p); });
  if (!trained.ok()) {
    return recorder.record_error().ok() ? trained.status() : recorder.record_error();
  }
  result.set_resumed_from_step(trained->resumed_from_step);
  result.set_steps(trained->steps);
  result.set_final_loss(trained->final_loss);
  result.set_seconds(trained->seconds);
  LogEvent("training_rank_finished", {{"job", MakeName("jobs", context.id())},
                                      {"training_job", parent_name},
                                      {"rank", absl::StrCat(params.rank)},
                                      {"steps", absl::StrCat(trained->steps)},
                                      {"seconds", absl::StrFormat("%.1f", trained->seconds)}});
  return SetResult(context, result);
}

}  // namespace don::server
