#include "core/common/fresh_thread.h"

#include <dlfcn.h>

#include <exception>
#include <thread>

namespace don::common {
namespace {

// libgomp's per-thread thread count, looked up without linking OpenMP here (LibTorch, Open3D
// and PCL bring it; without it there is nothing to carry over).
using GetMaxThreads = int (*)();
using SetNumThreads = void (*)(int);

}  // namespace

void RunOnFreshThread(absl::FunctionRef<void()> work) {
  static const auto get_max =
      reinterpret_cast<GetMaxThreads>(dlsym(RTLD_DEFAULT, "omp_get_max_threads"));
  static const auto set_num =
      reinterpret_cast<SetNumThreads>(dlsym(RTLD_DEFAULT, "omp_set_num_threads"));
  const int threads = get_max != nullptr ? get_max() : 0;
  std::exception_ptr thrown;
  std::thread runner([&] {
    if (set_num != nullptr && threads > 0) set_num(threads);
    try {
      work();
    } catch (...) {
      thrown = std::current_exception();
    }
  });
  runner.join();
  if (thrown) std::rethrow_exception(thrown);
}

}  // namespace don::common
