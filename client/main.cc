// donctl: the command-line client of don_server. `donctl --help` lists the commands; the exit
// codes are in client/exit_codes.h.

#include <unistd.h>

#include <iostream>
#include <string>
#include <vector>

#include "client/context.h"

int main(int argc, char** argv) {
  std::vector<std::string> args(argv + 1, argv + argc);
  return don::client::RunDonctl(args, std::cout, std::cerr, isatty(STDERR_FILENO) == 1);
}
