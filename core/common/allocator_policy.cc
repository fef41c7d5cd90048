#include "core/common/allocator_policy.h"

#include <malloc.h>

namespace don::common {

void UseCachingMallocPolicy() {
  mallopt(M_MMAP_MAX, 0);
  mallopt(M_TRIM_THRESHOLD, 1 << 30);
  mallopt(M_ARENA_MAX, 1);
}

}  // namespace don::common
