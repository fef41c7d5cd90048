#include "tools/commands.h"

#include <cstdio>
#include <string>

namespace don::tools {

int ExitCodeFor(const absl::Status& status, const char* what) {
  if (status.ok()) return 0;
  std::fprintf(stderr, "don %s: %s\n", what, std::string(status.message()).c_str());
  switch (status.code()) {
    case absl::StatusCode::kInvalidArgument:
    case absl::StatusCode::kNotFound:
    case absl::StatusCode::kAlreadyExists:
    case absl::StatusCode::kOutOfRange:
      return 2;
    default:
      return 1;
  }
}

int RunCommand(const Command& command, int argc, char** argv) {
  if (WantsHelp(argc, argv, 2)) {
    std::printf("usage: don %s%s%s [flags]\n\n%s\n\nflags:\n%s", command.name.c_str(),
                command.arguments.empty() ? "" : " ", command.arguments.c_str(),
                command.summary.c_str(), FlagHelp(command.flags).c_str());
    return 0;
  }
  const absl::StatusOr<Flags> flags = Flags::Parse(argc, argv, 2, command.flags);
  if (!flags.ok()) {
    const int code = ExitCodeFor(flags.status(), command.name.c_str());
    std::fprintf(stderr, "  hint: `don %s --help` lists its flags\n", command.name.c_str());
    return code;
  }
  return ExitCodeFor(command.run(*flags), command.name.c_str());
}

}  // namespace don::tools
