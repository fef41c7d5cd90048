#include "core/common/status_macros.h"

#include <cstdio>
#include <cstdlib>

namespace don::internal {

void CheckFailed(const char* condition, const char* file, int line) {
  std::fprintf(stderr, "DON_CHECK failed: %s at %s:%d\n", condition, file, line);
  std::abort();
}

}  // namespace don::internal
