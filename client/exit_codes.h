#pragma once
// donctl's exit codes and how gRPC statuses map onto them.
//
//   0  ok
//   1  any other error (server unreachable, internal error, a job that failed, ...)
//   2  bad usage: an unknown or malformed flag, or a value the server rejected
//      (INVALID_ARGUMENT; its message names the field)
//   3  not found (NOT_FOUND): an unknown scene, job, model, frame or reference
//   4  failed precondition (FAILED_PRECONDITION): e.g. the robot is e-stopped, a model whose
//      training has not finished, a scene without masks
//   5  the call succeeded but found nothing to do it with: `grasp point` without a grasp
//      (no match, no valid depth, no feasible grasp) or an executed grasp that held nothing

#include <string>

#include "grpcpp/support/status.h"

namespace don::client {

enum ExitCode : int {
  kExitOk = 0,
  kExitError = 1,
  kExitUsage = 2,
  kExitNotFound = 3,
  kExitFailedPrecondition = 4,
  kExitNoResult = 5,
};

/// The exit code for a failed call's status code (kExitOk for OK).
ExitCode ExitCodeFor(grpc::StatusCode code);

/// "NOT_FOUND" etc.
std::string StatusCodeName(grpc::StatusCode code);

}  // namespace don::client
