// `don`: the local command-line tool (no server needed). `don --help` lists the commands,
// `don COMMAND --help` a command's flags (tools/commands.h).

#include <algorithm>
#include <cstdio>
#include <cstring>
#include <string>
#include <vector>

#include "core/common/allocator_policy.h"
#include "tools/commands.h"

namespace {

using don::tools::Command;

// Every command, in the order `don --help` lists them.
std::vector<Command> AllCommands() {
  return {don::tools::ObjectsCommand(),   don::tools::CollectCommand(),
          don::tools::ProcessCommand(),   don::tools::TrainCommand(),
          don::tools::EvaluateCommand(),  don::tools::ScatterCommand(),
          don::tools::KeypointsCommand(), don::tools::GraspCommand()};
}

void PrintUsage(FILE* out, const std::vector<Command>& commands) {
  size_t width = 0;
  for (const Command& command : commands) width = std::max(width, command.name.size());
  std::fprintf(out, "usage: don COMMAND [flags]\n\ncommands:\n");
  for (const Command& command : commands) {
    std::fprintf(out, "  %-*s  %s\n", static_cast<int>(width), command.name.c_str(),
                 command.summary.c_str());
  }
  std::fprintf(out, "\n`don COMMAND --help` lists a command's flags with their defaults.\n");
}

}  // namespace

int main(int argc, char** argv) {
  // Every command that runs the network (train, evaluate, scatter, grasp) reuses freed memory.
  don::common::UseCachingMallocPolicy();
  const std::vector<Command> commands = AllCommands();
  if (argc < 2) {
    PrintUsage(stderr, commands);
    return 2;
  }
  if (!std::strcmp(argv[1], "--help") || !std::strcmp(argv[1], "-h")) {
    PrintUsage(stdout, commands);
    return 0;
  }
  for (const Command& command : commands) {
    if (command.name == argv[1]) return don::tools::RunCommand(command, argc, argv);
  }
  std::fprintf(stderr, "don: unknown command '%s'\n\n", argv[1]);
  PrintUsage(stderr, commands);
  return 2;
}
