#pragma once
// Job helpers shared by the commands that start jobs (scenes collect, train, robot calibrate)
// and `jobs`: watching a job to its end with a live progress line, printing a job, and its exit
// code.

#include <functional>
#include <ostream>
#include <string>

#include "client/context.h"
#include "proto/don/v1/jobs.pb.h"

namespace don::client {

/// Streams the job (TrainingService.WatchTraining when `training`, else JobService.WatchJob)
/// until it ends, drawing the progress line on stderr (not with --json). On OK `*last` is the
/// job's terminal state. A failed stream (e.g. the server shut down) returns its status; the
/// job itself keeps running on the server.
grpc::Status WatchToEnd(Context& context, const std::string& job_name, bool training,
                        v1::Job* last);

/// The exit code of a job that ended: 0 if it SUCCEEDED, otherwise the code of its error (at
/// least 1), after reporting the error on stderr.
int JobExitCode(Context& context, const v1::Job& job);

/// Human description of a job over a few lines.
void PrintJob(std::ostream& out, const v1::Job& job);

/// For the commands that start a job: waits for it unless --detach (printing "<verb>: jobs/ID"
/// on stderr first), then prints it (the `succeeded` summary when it succeeded, the job
/// otherwise) and returns the exit code (0 with --detach).
int FinishJob(Context& context, const ParsedArgs& args, const char* verb, v1::Job job,
              const std::function<void(const v1::Job&)>& succeeded);

/// A fresh random request id (32 hex digits), so that a retried create is not run twice.
std::string NewRequestId();

}  // namespace don::client
