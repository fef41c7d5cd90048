// donctl jobs list | get | watch | cancel, and donctl train.

#include "absl/strings/ascii.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "client/context.h"
#include "client/jobs_common.h"
#include "client/output.h"
#include "proto/don/v1/jobs.grpc.pb.h"
#include "proto/don/v1/training.grpc.pb.h"

namespace don::client {
namespace {

using Kind = FlagSpec::Kind;

int ListJobs(Context& context, const ParsedArgs& args) {
  v1::JobState state = v1::JOB_STATE_UNSPECIFIED;
  if (args.Has("state")) {
    const std::string wanted = absl::AsciiStrToUpper(args.String("state"));
    if (!v1::JobState_Parse("JOB_STATE_" + wanted, &state) ||
        state == v1::JOB_STATE_UNSPECIFIED) {
      return context.Fail(kExitUsage,
                          absl::StrCat("--state: \"", args.String("state"),
                                       "\" is not a job state"),
                          "one of queued, running, succeeded, failed, cancelled, interrupted");
    }
  }
  auto stub = v1::JobService::NewStub(context.channel());
  v1::ListJobsResponse all;
  std::string token = args.String("page-token");
  do {
    v1::ListJobsRequest request;
    request.set_page_size(static_cast<int>(args.Int("page-size", 0)));
    request.set_page_token(token);
    request.set_state(state);
    v1::ListJobsResponse page;
    auto call = context.NewCall();
    grpc::Status status = stub->ListJobs(call.get(), request, &page);
    if (!status.ok()) return context.Fail(status);
    for (const v1::Job& job : page.jobs()) *all.add_jobs() = job;
    token = page.next_page_token();
    all.set_next_page_token(token);
  } while (args.Bool("all") && !token.empty());
  context.Emit(ToValue(all), [&] {
    Table table({"NAME", "TYPE", "STATE", "PROGRESS", "CREATED"});
    for (const v1::Job& job : all.jobs()) {
      table.Add({job.name(), JobTypeName(job.type()), JobStateName(job.state()),
                 absl::StrFormat("%.0f%%", 100 * job.progress().fraction()),
                 FormatTime(job.create_time())});
    }
    if (table.size() == 0) {
      context.out() << "no jobs\n";
    } else {
      table.Print(context.out());
    }
    if (!all.next_page_token().empty()) {
      context.out() << "more: --page-token=" << all.next_page_token() << " (or --all)\n";
    }
  });
  return kExitOk;
}

int GetJob(Context& context, const ParsedArgs& args) {
  auto stub = v1::JobService::NewStub(context.channel());
  v1::GetJobRequest request;
  request.set_name(ResourceName("jobs", args.positionals()[0]));
  v1::Job job;
  auto call = context.NewCall();
  grpc::Status status = stub->GetJob(call.get(), request, &job);
  if (!status.ok()) return context.Fail(status);
  context.Emit(ToValue(job), [&] { PrintJob(context.out(), job); });
  return kExitOk;
}

int WatchJob(Context& context, const ParsedArgs& args) {
  const std::string name = ResourceName("jobs", args.positionals()[0]);
  v1::Job job;
  grpc::Status status = WatchToEnd(context, name, /*training=*/false, &job);
  if (!status.ok()) return context.Fail(status);
  context.Emit(ToValue(job), [&] { PrintJob(context.out(), job); });
  return JobExitCode(context, job);
}

int CancelJob(Context& context, const ParsedArgs& args) {
  auto stub = v1::JobService::NewStub(context.channel());
  v1::CancelJobRequest request;
  request.set_name(ResourceName("jobs", args.positionals()[0]));
  v1::Job job;
  auto call = context.NewCall();
  grpc::Status status = stub->CancelJob(call.get(), request, &job);
  if (!status.ok()) return context.Fail(status);
  context.Emit(ToValue(job), [&] { PrintJob(context.out(), job); });
  return kExitOk;
}

int Train(Context& context, const ParsedArgs& args) {
  v1::SubmitTrainingRequest request;
  request.set_request_id(args.String("request-id", NewRequestId()));
  for (const std::string& scene : args.All("scene")) {
    request.add_scenes(ResourceName("scenes", scene));
  }
  if (request.scenes().empty()) {
    return context.Fail(kExitUsage, "--scene is required (a processed scene, scenes/ID)",
                        "repeat --scene for several scenes; `donctl scenes list` shows them");
  }
  request.set_preset(args.String("preset"));
  request.set_model_name(args.String("model-name"));
  if (const std::string init = args.String("init"); !init.empty()) {
    request.set_initial_model(ResourceName("models", init));
  }
  for (const std::string& label : args.All("scene-label")) request.add_scene_labels(label);
  v1::TrainingOverrides* o = request.mutable_overrides();
  o->set_steps(static_cast<int>(args.Int("steps", 0)));
  o->set_image_width(static_cast<int>(args.Int("image-width", 0)));
  o->set_descriptor_dim(static_cast<int>(args.Int("descriptor-dim", 0)));
  o->set_backbone(args.String("backbone"));
  o->set_pairs_per_step(static_cast<int>(args.Int("pairs-per-step", 0)));
  o->set_learning_rate(args.Double("learning-rate", 0));
  o->set_checkpoint_every(static_cast<int>(args.Int("checkpoint-every", 0)));
  o->set_seed(static_cast<uint32_t>(args.Int("seed", 0)));
  o->set_matches_per_pair(static_cast<int>(args.Int("matches-per-pair", 0)));
  o->set_min_pair_distance_m(args.Double("min-pair-distance-m", 0));
  request.set_world_size(static_cast<int>(args.Int("world-size", 0)));
  request.set_collective_timeout_s(args.Double("collective-timeout-s", 0));

  auto stub = v1::TrainingService::NewStub(context.channel());
  auto call = context.NewCall();
  v1::Job job;
  grpc::Status status = stub->SubmitTraining(call.get(), request, &job);
  if (!status.ok()) return context.Fail(status);
  if (!args.Bool("detach")) {
    if (!context.json()) context.err() << "training: " << job.name() << "\n";
    v1::Job last;
    status = WatchToEnd(context, job.name(), /*training=*/true, &last);
    if (!status.ok()) return context.Fail(status);
    job = last;
  }
  context.Emit(ToValue(job), [&] {
    if (job.state() == v1::JOB_STATE_SUCCEEDED) {
      const v1::TrainingResult& t = job.training();
      const std::string version =
          t.model_name().empty()
              ? std::string()
              : absl::StrFormat(" (models/%s/versions/%d)", t.model_name(), t.model_version());
      context.out() << absl::StrFormat("%s%s  %d steps, final loss %.4f, %s\n", t.model(),
                                       version, t.steps(), t.final_loss(),
                                       FormatDuration(t.seconds()));
    } else {
      PrintJob(context.out(), job);
    }
  });
  return args.Bool("detach") ? kExitOk : JobExitCode(context, job);
}

int ListPresets(Context& context, const ParsedArgs&) {
  auto stub = v1::TrainingService::NewStub(context.channel());
  auto call = context.NewCall();
  v1::ListTrainingPresetsResponse response;
  grpc::Status status = stub->ListTrainingPresets(call.get(), {}, &response);
  if (!status.ok()) return context.Fail(status);
  google::protobuf::Value out;
  auto& fields = *out.mutable_struct_value()->mutable_fields();
  fields["default_preset"] = StringValue(response.default_preset());
  auto* presets = fields["presets"].mutable_list_value();
  for (const v1::TrainingPreset& p : response.presets()) {
    google::protobuf::Value preset;
    auto& f = *preset.mutable_struct_value()->mutable_fields();
    f["name"] = StringValue(p.name());
    f["description"] = StringValue(p.description());
    f["backbone"] = StringValue(p.backbone());
    f["decoder"] = StringValue(p.decoder());
    f["descriptor_dim"] = NumberValue(p.descriptor_dim());
    f["normalize_descriptors"] = BoolValue(p.normalize_descriptors());
    f["image_width"] = NumberValue(p.image_width());
    f["image_height"] = NumberValue(p.image_height());
    f["loss"] = StringValue(p.loss());
    f["steps"] = NumberValue(p.steps());
    f["pairs_per_step"] = NumberValue(p.pairs_per_step());
    f["learning_rate"] = NumberValue(p.learning_rate());
    f["cross_object_probability"] = NumberValue(p.cross_object_probability());
    f["synthetic_multi_object_probability"] =
        NumberValue(p.synthetic_multi_object_probability());
    f["cross_instance_probability"] = NumberValue(p.cross_instance_probability());
    f["needs_scene_labels"] = BoolValue(p.needs_scene_labels());
    f["crop_width"] = NumberValue(p.crop_width());
    f["crop_height"] = NumberValue(p.crop_height());
    f["upsampling"] = StringValue(p.upsampling());
    *presets->add_values() = preset;
  }
  context.Emit(out, [&] {
    Table table({"PRESET", "NETWORK", "SIZE", "D", "LOSS", "STEPS", "PAIRS", "LR", "LABELS"});
    for (const v1::TrainingPreset& p : response.presets()) {
      table.Add({p.name() == response.default_preset() ? p.name() + " (default)" : p.name(),
                 absl::StrCat(p.backbone(), "+", p.decoder()),
                 absl::StrCat(p.image_width(), "x", p.image_height(),
                              p.crop_width() > 0
                                  ? absl::StrCat(" (", p.crop_width(), "x", p.crop_height(),
                                                 " crops)")
                                  : ""),
                 absl::StrCat(p.descriptor_dim(), p.normalize_descriptors() ? " unit" : ""),
                 p.loss(), absl::StrCat(p.steps()), absl::StrCat(p.pairs_per_step()),
                 absl::StrFormat("%g", p.learning_rate()),
                 p.needs_scene_labels() ? "needed" : "-"});
    }
    table.Print(context.out());
    for (const v1::TrainingPreset& p : response.presets()) {
      context.out() << "  " << p.name() << ": " << p.description() << "\n";
    }
  });
  return kExitOk;
}

}  // namespace

std::vector<Command> JobCommands() {
  Command list;
  list.group = "jobs";
  list.verb = "list";
  list.summary = "list jobs, newest first";
  list.flags = PageFlags();
  list.flags.push_back({"state", Kind::kString, "STATE", "every state",
                        "only jobs in this state (queued, running, succeeded, failed, ...)"});
  list.run = ListJobs;

  Command get;
  get.group = "jobs";
  get.verb = "get";
  get.arguments = "JOB";
  get.min_positionals = get.max_positionals = 1;
  get.summary = "show one job";
  get.run = GetJob;

  Command watch;
  watch.group = "jobs";
  watch.verb = "watch";
  watch.arguments = "JOB";
  watch.min_positionals = watch.max_positionals = 1;
  watch.summary = "follow a job to its end with a live progress line; exit code as the job's";
  watch.run = WatchJob;

  Command cancel;
  cancel.group = "jobs";
  cancel.verb = "cancel";
  cancel.arguments = "JOB";
  cancel.min_positionals = cancel.max_positionals = 1;
  cancel.summary = "cancel a queued or running job";
  cancel.run = CancelJob;

  Command train;
  train.group = "train";
  train.summary =
      "train a descriptor model on processed scenes (a job): live step, loss, hard-negative "
      "rate and ETA; prints the model unless --detach";
  train.flags = {
      {"scene", Kind::kString, "SCENE", "", "processed scene (scenes/ID); at least one is required",
       true},
      {"preset", Kind::kString, "NAME", "cpu-default",
       "a training preset; `donctl train presets` lists them"},
      {"model-name", Kind::kString, "NAME", "none (the model has only its id)",
       "register the model as the next version of NAME (models/NAME, models/NAME@LABEL)"},
      {"init", Kind::kString, "MODEL", "none (a fresh network)",
       "start from this model's weights (models/ID, models/NAME, models/NAME@LABEL), e.g. a base "
       "trained with --preset cpu-base on many objects"},
      {"scene-label", Kind::kString, "LABEL", "each scene's scene_info.yaml",
       "the object in each --scene, one per scene in order (multi-object presets)", true},
      {"steps", Kind::kInt, "N", "the preset's", "training steps"},
      {"image-width", Kind::kInt, "PX", "the preset's",
       "training image width (height = width * 3 / 4)"},
      {"descriptor-dim", Kind::kInt, "D", "the preset's", "descriptor dimension"},
      {"backbone", Kind::kString, "NAME", "the preset's", "resnet18 or resnet34"},
      {"pairs-per-step", Kind::kInt, "N", "the preset's", "image pairs per step"},
      {"learning-rate", Kind::kDouble, "X", "the preset's", "Adam learning rate"},
      {"checkpoint-every", Kind::kInt, "N", "the preset's", "steps between checkpoints"},
      {"seed", Kind::kInt, "N", "the preset's", "training seed"},
      {"matches-per-pair", Kind::kInt, "N", "the preset's", "sampled matches per image pair"},
      {"min-pair-distance-m", Kind::kDouble, "M", "the preset's",
       "least camera distance of a pair's frames"},
      {"world-size", Kind::kInt, "N", "1",
       "data-parallel training over N server processes (ranks; needs servers sharing a "
       "PostgreSQL job store, with N free training workers among them)"},
      {"collective-timeout-s", Kind::kDouble, "S", "60",
       "data-parallel: the longest the ranks' rendezvous and each all-reduce wait"},
      {"request-id", Kind::kString, "ID", "random", "idempotency key"},
      {"detach", Kind::kBool, "", "", "print the job and return without waiting"},
  };
  train.field_flags = {{"scenes", "--scene"},
                       {"preset", "--preset"},
                       {"model_name", "--model-name"},
                       {"initial_model", "--init"},
                       {"scene_labels", "--scene-label"},
                       {"overrides.steps", "--steps"},
                       {"steps", "--steps"},
                       {"image_width", "--image-width"},
                       {"descriptor_dim", "--descriptor-dim"},
                       {"backbone", "--backbone"},
                       {"pairs_per_step", "--pairs-per-step"},
                       {"learning_rate", "--learning-rate"},
                       {"checkpoint_every", "--checkpoint-every"},
                       {"matches_per_pair", "--matches-per-pair"},
                       {"min_pair_distance_m", "--min-pair-distance-m"},
                       {"world_size", "--world-size"},
                       {"collective_timeout_s", "--collective-timeout-s"},
                       {"request_id", "--request-id"}};
  train.run = Train;

  Command presets;
  presets.group = "train";
  presets.verb = "presets";
  presets.summary =
      "list the training presets the server accepts (--preset), with the settings each chooses";
  presets.run = ListPresets;
  return {list, get, watch, cancel, train, presets};
}

}  // namespace don::client
