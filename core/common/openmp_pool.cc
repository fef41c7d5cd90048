#include "core/common/openmp_pool.h"

#include <dlfcn.h>

namespace don::common {
namespace {

// omp_pause_resource_all(omp_pause_soft), looked up without linking OpenMP here (LibTorch,
// Open3D and PCL bring it; without it there is no pool to end).
using PauseResourceAll = int (*)(int);
constexpr int kOmpPauseSoft = 1;

void ReleasePool() {
  static const auto pause =
      reinterpret_cast<PauseResourceAll>(dlsym(RTLD_DEFAULT, "omp_pause_resource_all"));
  if (pause != nullptr) pause(kOmpPauseSoft);  // -1 inside a parallel region: nothing to do
}

// Releases on every way out of the work, exceptions included.
struct ReleaseOnExit {
  ~ReleaseOnExit() { ReleasePool(); }
};

}  // namespace

void RunReleasingOpenMpPool(absl::FunctionRef<void()> work) {
  ReleaseOnExit release;
  work();
}

}  // namespace don::common
