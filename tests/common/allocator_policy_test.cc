#include "core/common/allocator_policy.h"

#include <sys/resource.h>

#include <cstring>
#include <memory>
#include <thread>
#include <vector>

#include "gtest/gtest.h"

namespace don::common {
namespace {

// Minor page faults of the calling thread.
long ThreadMinorFaults() {
  rusage usage{};
  getrusage(RUSAGE_THREAD, &usage);
  return usage.ru_minflt;
}

// Allocates, touches and frees 4 blocks of 48 MiB (a network step's activations, in size).
void AllocateAndFree() {
  constexpr size_t kBlock = size_t{48} << 20;
  std::vector<std::unique_ptr<char[]>> blocks;
  for (int i = 0; i < 4; ++i) {
    blocks.emplace_back(new char[kBlock]);
    std::memset(blocks.back().get(), 1, kBlock);
  }
}

// On a thread other than main (a server's job or batcher thread): without one arena, glibc
// gives it its own arena, whose heaps are unmapped once wholly free, so the second round
// faults its 49,152 pages in again; without M_MMAP_MAX = 0 each block is an mmap of its own.
TEST(AllocatorPolicyTest, AThreadReusesFreedMemoryWithoutFaultingItInAgain) {
  UseCachingMallocPolicy();
  long faults = -1;
  std::thread worker([&] {
    AllocateAndFree();
    const long before = ThreadMinorFaults();
    AllocateAndFree();
    faults = ThreadMinorFaults() - before;
  });
  worker.join();
  EXPECT_GE(faults, 0);
  EXPECT_LT(faults, 2000) << "the second round of 192 MiB faulted " << faults << " pages in";
}

}  // namespace
}  // namespace don::common
