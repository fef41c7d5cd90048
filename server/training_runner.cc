#include "server/training_runner.h"

#include <algorithm>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/common/status_macros.h"
#include "core/scene/scene_log.h"
#include "google/protobuf/util/json_util.h"
#include "proto/don/v1/jobs.pb.h"
#include "server/log.h"
#include "server/model_names.h"
#include "server/resource_names.h"
#include "core/training/presets.h"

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

}  // namespace

absl::StatusOr<training::TrainerOptions> TrainerOptionsFor(const v1::SubmitTrainingRequest& request,
                                                           SceneStore& scenes,
                                                           const fs::path& output_dir,
                                                           int torch_threads,
                                                           const std::string& device) {
  if (request.request_id().size() > 128) {
    return absl::InvalidArgumentError("request_id has more than 128 characters");
  }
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
  options.output_dir = output_dir;
  options.num_threads = std::max(1, torch_threads);
  options.model.num_threads = options.num_threads;
  options.model.device = device;
  absl::Status valid = training::ValidateTrainerOptions(options);
  if (!valid.ok()) return absl::InvalidArgumentError(absl::StrCat("overrides: ", valid.message()));
  return options;
}

absl::Status TrainingRunner::Validate(const v1::SubmitTrainingRequest& request) const {
  return TrainerOptionsFor(request, *scenes_, "validation-only", torch_threads_, device_).status();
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
      TrainerOptionsFor(request, *scenes_, output_dir, torch_threads_, device_);
  if (!options.ok()) {
    models_->DiscardTraining(id);
    return options.status();
  }
  DON_RETURN_IF_ERROR(context.ReportProgress(0.0, "loading scenes"));

  bool first_report = true;
  absl::Status record_error;
  absl::StatusOr<training::TrainingResult> trained =
      training::Train(*options, [&](const training::TrainingProgress& p) {
        if (first_report) {
          result.set_resumed_from_step(p.step - 1);
          first_report = false;
        }
        if (observer_) observer_(id, p);
        ProgressToProto(p, result.mutable_progress());
        record_error = SetResult(context, result);
        if (!record_error.ok()) return false;
        const absl::Status reported = context.ReportProgress(
            static_cast<double>(p.step) / std::max(1, p.total_steps),
            absl::StrFormat("step %d/%d: loss %.4f, hard negatives %.3f, %.2f steps/s, ETA %.0f s",
                            p.step, p.total_steps, p.loss, p.hard_negative_rate, p.steps_per_second,
                            p.eta_seconds));
        if (!reported.ok() && !absl::IsCancelled(reported)) record_error = reported;
        return reported.ok();
      });
  if (!trained.ok()) {
    if (!context.shutdown_requested()) models_->DiscardTraining(id);
    return record_error.ok() ? trained.status() : record_error;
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

}  // namespace don::server
