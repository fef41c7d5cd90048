#pragma once
// Subcommands of the `don` tool. Each is declared once as a Command: its name, usage, summary
// and flags (tools/flags.h), which are both what its parser accepts and what `don NAME --help`
// prints. Exit codes: 0 success, 1 runtime failure, 2 bad usage / invalid argument.

#include <functional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "tools/flags.h"

namespace don::tools {

/// One `don` subcommand.
struct Command {
  std::string name;       ///< "collect"
  std::string arguments;  ///< the usage line's required flags: "--out DIR --objects A,B"
  std::string summary;    ///< one line, for `don --help`
  std::vector<FlagSpec> flags;
  std::function<absl::Status(const Flags&)> run;
};

Command ObjectsCommand();
Command CollectCommand();
Command ProcessCommand();
Command TrainCommand();
Command EvaluateCommand();
Command ScatterCommand();
Command KeypointsCommand();
Command GraspCommand();

/// `don NAME argv[2..]`: with --help or -h, the command's usage, summary and every flag with its
/// default on stdout, exit 0; otherwise its flags parsed against command.flags (an unknown flag
/// is a usage error naming the known ones) and the command run. Returns the exit code.
int RunCommand(const Command& command, int argc, char** argv);

/// Maps a status to an exit code, printing its message to stderr.
int ExitCodeFor(const absl::Status& status, const char* what);

}  // namespace don::tools
