#pragma once
// Runs the real `don` executable (DON_TOOL_PATH) for the tool tests.

#include <sys/wait.h>

#include <array>
#include <cstdio>
#include <string>

namespace don::testing {

struct DonResult {
  int exit_code;
  std::string output;  ///< stdout and stderr together
};

/// `don ARGS` through the shell; its exit code and output.
inline DonResult RunDon(const std::string& args) {
  const std::string command = std::string(DON_TOOL_PATH) + " " + args + " 2>&1";
  FILE* pipe = popen(command.c_str(), "r");
  std::string output;
  std::array<char, 4096> buffer;
  while (size_t n = fread(buffer.data(), 1, buffer.size(), pipe)) output.append(buffer.data(), n);
  const int status = pclose(pipe);
  return {WEXITSTATUS(status), output};
}

}  // namespace don::testing
