#include "client/jobs_common.h"

#include <random>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "client/output.h"
#include "proto/don/v1/jobs.grpc.pb.h"
#include "proto/don/v1/training.grpc.pb.h"

namespace don::client {

grpc::Status WatchToEnd(Context& context, const std::string& job_name, bool training,
                        v1::Job* last) {
  auto call = context.NewCall(/*with_deadline=*/false);
  std::unique_ptr<grpc::ClientReader<v1::Job>> reader;
  std::unique_ptr<v1::TrainingService::Stub> training_stub;
  std::unique_ptr<v1::JobService::Stub> job_stub;
  if (training) {
    training_stub = v1::TrainingService::NewStub(context.channel());
    v1::WatchTrainingRequest request;
    request.set_name(job_name);
    reader = training_stub->WatchTraining(call.get(), request);
  } else {
    job_stub = v1::JobService::NewStub(context.channel());
    v1::WatchJobRequest request;
    request.set_name(job_name);
    reader = job_stub->WatchJob(call.get(), request);
  }
  ProgressPrinter progress(context.err(), context.err_is_terminal());
  v1::Job job;
  bool any = false;
  while (reader->Read(&job)) {
    any = true;
    *last = job;
    if (!context.json()) progress.Update(job);
  }
  if (!context.json()) progress.Finish();
  grpc::Status status = reader->Finish();
  if (status.ok() && !any) {
    return grpc::Status(grpc::StatusCode::INTERNAL, "the watch stream ended without a job");
  }
  if (!status.ok() && status.error_code() == grpc::StatusCode::UNAVAILABLE && any) {
    return grpc::Status(status.error_code(),
                        absl::StrCat(status.error_message(), " (", job_name,
                                     " keeps its state on the server; `donctl jobs watch ",
                                     job_name, "` once it is back)"));
  }
  return status;
}

int JobExitCode(Context& context, const v1::Job& job) {
  if (job.state() == v1::JOB_STATE_SUCCEEDED) return kExitOk;
  const grpc::StatusCode code = job.error().code() == 0
                                    ? grpc::StatusCode::UNKNOWN
                                    : static_cast<grpc::StatusCode>(job.error().code());
  const std::string message =
      absl::StrCat(job.name(), " ended ", JobStateName(job.state()),
                   job.error().message().empty() ? "" : ": ", job.error().message());
  const int exit_code = std::max<int>(kExitError, ExitCodeFor(code));
  // With --json the job itself (with its error) is the output; only the code tells.
  if (!context.json()) {
    context.err() << message << "\n";
    if (code == grpc::StatusCode::FAILED_PRECONDITION &&
        job.error().message().find("e-stop") != std::string::npos) {
      context.err() << "  hint: clear the e-stop with `donctl robot reset` and start it again\n";
    }
  }
  return exit_code;
}

void PrintJob(std::ostream& out, const v1::Job& job) {
  out << job.name() << "  " << JobTypeName(job.type()) << "  " << JobStateName(job.state())
      << "\n";
  out << "  progress: " << ProgressLine(job) << "\n";
  out << "  created " << FormatTime(job.create_time()) << ", started "
      << FormatTime(job.start_time()) << ", ended " << FormatTime(job.end_time()) << "\n";
  if (job.has_error() && job.error().code() != 0) {
    out << "  error: " << StatusCodeName(static_cast<grpc::StatusCode>(job.error().code()))
        << ": " << job.error().message() << "\n";
  }
  if (job.has_collect_scenes() && job.collect_scenes().scenes_size() > 0) {
    out << "  scenes: " << absl::StrJoin(job.collect_scenes().scenes(), " ") << "\n";
  }
  if (job.has_training()) {
    const v1::TrainingResult& t = job.training();
    if (!t.model().empty()) out << "  model: " << t.model() << "\n";
    if (!t.training_job().empty()) {
      out << absl::StrFormat("  rank %d of %d of %s\n", t.rank(), t.world_size(), t.training_job());
    } else if (t.world_size() > 1) {
      out << absl::StrFormat("  %d ranks (%d restarts):", t.world_size(), t.rank_restarts());
      for (const v1::TrainingRank& rank : t.ranks()) {
        out << absl::StrFormat(" %d=%s@%s", rank.rank(), rank.job(),
                               rank.server().empty() ? "(queued)" : rank.server());
      }
      out << "\n";
    }
    if (t.resumed_from_step() > 0) out << "  resumed from step " << t.resumed_from_step() << "\n";
    if (t.steps() > 0) {
      out << absl::StrFormat("  %d steps, final loss %.4f, %s\n", t.steps(), t.final_loss(),
                             FormatDuration(t.seconds()));
    }
  }
  if (job.has_calibration()) {
    const v1::HandEyeCalibration& c = job.calibration();
    out << absl::StrFormat(
        "  calibration: rms %.3f px over %d/%d views, moved X_EC %.3f deg %.2f mm\n", c.rms_px(),
        c.views_used(), c.views_planned(), c.change_rotation_deg(), c.change_translation_mm());
  }
  if (!job.request_id().empty()) out << "  request id: " << job.request_id() << "\n";
}

int FinishJob(Context& context, const ParsedArgs& args, const char* verb, v1::Job job,
              const std::function<void(const v1::Job&)>& succeeded) {
  if (!args.Bool("detach")) {
    if (!context.json()) context.err() << verb << ": " << job.name() << "\n";
    v1::Job last;
    grpc::Status status = WatchToEnd(context, job.name(), /*training=*/false, &last);
    if (!status.ok()) return context.Fail(status);
    job = last;
  }
  context.Emit(ToValue(job), [&] {
    if (job.state() == v1::JOB_STATE_SUCCEEDED) {
      succeeded(job);
    } else {
      PrintJob(context.out(), job);
    }
  });
  return args.Bool("detach") ? kExitOk : JobExitCode(context, job);
}

std::string NewRequestId() {
  std::random_device device;
  std::mt19937_64 rng((static_cast<uint64_t>(device()) << 32) ^ device());
  return absl::StrFormat("%016x%016x", rng(), rng());
}

}  // namespace don::client
