#pragma once
// Job helpers shared by the commands that start jobs (scenes collect, train) and `jobs`:
// watching a job to its end with a live progress line, printing a job, and its exit code.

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

/// A fresh random request id (32 hex digits), so that a retried create is not run twice.
std::string NewRequestId();

}  // namespace don::client
