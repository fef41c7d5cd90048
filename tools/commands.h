#pragma once
// Subcommands of the `don` tool. Each returns the process exit code: 0 success, 1 runtime
// failure, 2 bad usage / invalid argument.

#include "absl/status/status.h"

namespace don::tools {

int RunObjects(int argc, char** argv);
int RunCollect(int argc, char** argv);
int RunProcess(int argc, char** argv);
int RunTrain(int argc, char** argv);
int RunGrasp(int argc, char** argv);
int RunEvaluate(int argc, char** argv);
int RunScatter(int argc, char** argv);
int RunKeypoints(int argc, char** argv);

/// Maps a status to an exit code, printing its message to stderr.
int ExitCodeFor(const absl::Status& status, const char* what);

}  // namespace don::tools
