// core/common/openmp_pool.h with LibTorch's OpenMP (libgomp), the runtime whose per-thread
// worker pools it is for. Here rather than with core/common's tests: it needs a real OpenMP
// runtime, which comes with LibTorch.
#include "core/common/openmp_pool.h"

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

class OpenMpPoolTest : public testing::Test {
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

TEST_F(OpenMpPoolTest, AThreadsOpenMpPoolOutlivesItsParallelRegion) {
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

TEST_F(OpenMpPoolTest, ThePoolEndsWithTheWorkAndTheThreadStays) {
  std::promise<void> release;
  std::promise<int> inside, after;
  std::thread worker([&] {
    RunReleasingOpenMpPool([&] {
      ParallelRegion();
      inside.set_value(ThreadsOfThisProcess());
    });
    after.set_value(SettleTo(before_ + 1));  // this thread alone: its pool ended
    release.get_future().wait();
  });
  EXPECT_GE(inside.get_future().get(), before_ + 2);
  // Only the worker's own pool ends: the main thread's (from SetUp) stays.
  EXPECT_EQ(after.get_future().get(), before_ + 1);
  release.set_value();
  worker.join();
  EXPECT_EQ(SettleTo(before_), before_);
}

TEST_F(OpenMpPoolTest, ThePoolEndsWhenTheWorkThrows) {
  std::promise<int> after;
  std::thread worker([&] {
    EXPECT_THROW(RunReleasingOpenMpPool([] {
                   ParallelRegion();
                   throw std::runtime_error("from the work");
                 }),
                 std::runtime_error);
    after.set_value(SettleTo(before_ + 1));
  });
  EXPECT_EQ(after.get_future().get(), before_ + 1);
  worker.join();
}

TEST(OpenMpPoolNoRegionTest, KeepsTheCallersThreadAndThreadCount) {
  const int before = omp_get_max_threads();
  omp_set_num_threads(3);
  const std::thread::id caller = std::this_thread::get_id();
  std::thread::id ran_on;
  int seen = 0;
  RunReleasingOpenMpPool([&] {
    ran_on = std::this_thread::get_id();
    seen = omp_get_max_threads();
  });
  EXPECT_EQ(ran_on, caller);
  EXPECT_EQ(seen, 3);
  EXPECT_EQ(omp_get_max_threads(), 3);
  omp_set_num_threads(before);
}

}  // namespace
}  // namespace don::common
