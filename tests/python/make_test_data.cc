// make_test_data DATA_DIR [COUNT]: writes COUNT (default 2) processed test scenes (a textured box,
// 64x48; tests/server/training_fixture.h) into a don_server data directory that no server is
// using, and prints their names ("scenes/{id}"), one per line. Used by the Python client test and
// the server load benchmark, which then train a model on them through the API.

#include <cstdio>
#include <cstdlib>
#include <string>

#include "server/log.h"
#include "tests/server/training_fixture.h"

int main(int argc, char** argv) {
  if (argc < 2 || argc > 3) {
    std::fprintf(stderr, "usage: make_test_data DATA_DIR [COUNT]\n");
    return 2;
  }
  const int count = argc == 3 ? std::atoi(argv[2]) : 2;
  if (count < 1 || count > 16) {
    std::fprintf(stderr, "make_test_data: COUNT must be in [1, 16], got %s\n", argv[2]);
    return 2;
  }
  don::server::SetLoggingEnabled(false);
  const std::vector<std::string> names =
      don::server::testing::ImportProcessedScenes(argv[1], count);
  if (static_cast<int>(names.size()) != count) {
    std::fprintf(stderr, "make_test_data: could not write the scenes into %s\n", argv[1]);
    return 1;
  }
  for (const std::string& name : names) std::printf("%s\n", name.c_str());
  return 0;
}
