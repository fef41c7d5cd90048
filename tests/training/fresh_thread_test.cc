// core/common/fresh_thread.h with LibTorch's OpenMP (libgomp), the runtime whose per-thread
// worker pools it is for. Here rather than with core/common's tests: it needs a real OpenMP
// runtime, which comes with LibTorch.
#include "core/common/fresh_thread.h"

#include <dlfcn.h>

#include <chrono>
#include <filesystem>
#include <future>
#include <stdexcept>
#include <thread>

#include "gtest/gtest.h"
#include "torch/torch.h"

// libgomp's own calls (it comes with LibTorch; looked up, as the helper does, rather than
// linked): at::get_num_threads would hide the carry-over, since LibTorch applies its
// process-wide setting to each thread it first runs on.
int omp_get_max_threads() {
  static const auto f = reinterpret_cast<int (*)()>(dlsym(RTLD_DEFAULT, "omp_get_max_threads"));
  return f();
}
void omp_set_num_threads(int n) {
  static const auto f =
      reinterpret_cast<void (*)(int)>(dlsym(RTLD_DEFAULT, "omp_set_num_threads"));
  f(n);
}

namespace don::common {
namespace {

int ThreadsOfThisProcess() {
  int n = 0;
  for ([[maybe_unused]] const auto& entry :
       std::filesystem::directory_iterator("/proc/self/task")) {
    ++n;
  }
  return n;
}

// Waits (up to 5 s) for the process to have `expected` threads: pool workers leave a moment
// after they are released.
int SettleTo(int expected) {
  int now = ThreadsOfThisProcess();
  for (int i = 0; i < 500 && now != expected; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
    now = ThreadsOfThisProcess();
  }
  return now;
}

// A parallel region of two threads (the caller and one pool worker) inside LibTorch, which is
// built with OpenMP (at::parallel_for in this file would not be: no -fopenmp here).
void ParallelRegion() {
  torch::Tensor x = torch::ones({1 << 22});
  x.mul_(2);
  EXPECT_EQ(x.sum().item<double>(), 2.0 * (1 << 22));
}

class FreshThreadPoolTest : public testing::Test {
 protected:
  void SetUp() override {
    if (std::thread::hardware_concurrency() < 2) GTEST_SKIP() << "needs 2 CPUs for a team";
    // LibTorch's own threads (and the main thread's pool) exist before anything is counted.
    at::set_num_threads(2);
    ParallelRegion();
    before_ = SettleTo(ThreadsOfThisProcess());
  }
  int before_ = 0;
};

TEST_F(FreshThreadPoolTest, AThreadsOpenMpPoolOutlivesItsParallelRegion) {
  std::promise<void> release;
  std::promise<void> ran;
  std::thread worker([&] {
    ParallelRegion();
    ran.set_value();
    release.get_future().wait();
  });
  ran.get_future().wait();
  // The worker thread and the idle pool worker its region left behind.
  EXPECT_GE(ThreadsOfThisProcess(), before_ + 2);
  release.set_value();
  worker.join();
  EXPECT_EQ(SettleTo(before_), before_);
}

TEST_F(FreshThreadPoolTest, ThePoolEndsWithTheFreshThread) {
  int inside = 0;
  RunOnFreshThread([&] {
    ParallelRegion();
    inside = ThreadsOfThisProcess();
  });
  EXPECT_GE(inside, before_ + 2);
  EXPECT_EQ(SettleTo(before_), before_);
}

TEST(FreshThreadTest, CarriesTheCallersOpenMpThreadCountOver) {
  const int before = omp_get_max_threads();
  for (int threads : {3, 1}) {
    omp_set_num_threads(threads);
    int seen = 0;
    RunOnFreshThread([&] { seen = omp_get_max_threads(); });
    EXPECT_EQ(seen, threads);
  }
  omp_set_num_threads(before);
}

TEST(FreshThreadTest, RethrowsWhatTheWorkThrows) {
  EXPECT_THROW(RunOnFreshThread([] { throw std::runtime_error("from the work"); }),
               std::runtime_error);
}

}  // namespace
}  // namespace don::common
