#include "core/training/thread_governor.h"

#include <chrono>
#include <vector>

#include "gtest/gtest.h"

namespace don::training {
namespace {

// A sample `others` cores of other processes' work and `self` of this one's after `wall_s`.
CpuSample After(const CpuSample& from, double wall_s, double others, double self) {
  CpuSample next = from;
  next.wall_s += wall_s;
  next.self_s += self * wall_s;
  next.cores_busy_s += (others + self) * wall_s;
  return next;
}

TEST(ThreadsForLoadTest, CountsTheCoresOtherProcessesLeaveFree) {
  const CpuSample start;
  // Two cores; the training itself busy on both: nothing else, keep both.
  EXPECT_EQ(ThreadsForLoad(start, After(start, 2, 0.0, 2.0), 2, 2), 2);
  EXPECT_EQ(ThreadsForLoad(start, After(start, 2, 0.3, 1.7), 2, 2), 2);
  // One busy process elsewhere (it gets ~0.9 of a core beside a nice +10 job): one thread.
  EXPECT_EQ(ThreadsForLoad(start, After(start, 2, 0.9, 1.1), 2, 2), 1);
  // Both cores taken: still one thread, never zero.
  EXPECT_EQ(ThreadsForLoad(start, After(start, 2, 2.0, 0.0), 2, 2), 1);
  // Never more than asked for, nor than free.
  EXPECT_EQ(ThreadsForLoad(start, After(start, 2, 1.0, 0.5), 8, 4), 4);
  EXPECT_EQ(ThreadsForLoad(start, After(start, 2, 5.0, 0.5), 8, 4), 3);
  EXPECT_EQ(ThreadsForLoad(start, After(start, 2, 0.0, 0.0), 2, 1), 1);
  // No time passed: nothing measured, keep the most.
  EXPECT_EQ(ThreadsForLoad(start, start, 2, 2), 2);
}

// A scripted load: other processes' cores per window, 1 s windows.
struct ScriptedLoad {
  std::vector<double> others;  // per window
  size_t window = 0;
  double t = 0;  // wall clock of the next sample
  CpuSample now;
  absl::StatusOr<CpuSample> Sample() {
    const CpuSample sample = now;
    // Each call is 0.5 s after the last: two calls per window.
    const double load = window < others.size() ? others[window] : 0.0;
    now = After(now, 0.5, load, 1.0);
    t += 0.5;
    if (t >= 1.0 * (window + 1)) ++window;
    return sample;
  }
};

TEST(ThreadGovernorTest, GivesWayAfterTwoLoadedWindowsAndTakesTheCoresBack) {
  ScriptedLoad load;
  // 2 quiet windows, a 1-window burst, 3 loaded windows, then quiet.
  load.others = {0, 0, 1.0, 0, 1.0, 1.0, 1.0, 0, 0, 0, 0};
  ThreadGovernor governor(
      2, 2, [&load] { return load.Sample(); }, 1.0);
  std::vector<int> threads;
  for (int call = 0; call < 22; ++call) threads.push_back(governor.Update());
  // Starts at 2; the single loaded window (the burst) does not move it; two in a row do, and
  // two quiet windows in a row give the core back.
  EXPECT_EQ(threads.front(), 2);
  EXPECT_EQ(governor.changes(), 2);
  EXPECT_EQ(governor.threads(), 2);
  int lowest = 2;
  for (int t : threads) lowest = std::min(lowest, t);
  EXPECT_EQ(lowest, 1);
  // Window i is decided at call 2i + 1: the burst (window 2) at call 5, the three loaded
  // windows (4-6) at calls 9, 11 and 13, so it goes down at call 11, not before.
  for (int call = 0; call <= 10; ++call) EXPECT_EQ(threads[call], 2) << "call " << call;
}

TEST(ThreadGovernorTest, OneThreadOrNoSamplesChangeNothing) {
  ScriptedLoad load;
  load.others = {2, 2, 2, 2, 2, 2};
  ThreadGovernor single(
      1, 2, [&load] { return load.Sample(); }, 1.0);
  for (int call = 0; call < 12; ++call) EXPECT_EQ(single.Update(), 1);
  ThreadGovernor blind(
      2, 2, [] { return absl::StatusOr<CpuSample>(absl::UnavailableError("no /proc")); }, 1.0);
  for (int call = 0; call < 4; ++call) EXPECT_EQ(blind.Update(), 2);
  EXPECT_EQ(blind.changes(), 0);
}

TEST(SampleCpuTest, CountsThisProcesssCpuTimeInsideItsCoresBusyTime) {
  const std::vector<int> cpus = AllowedCpus();
  ASSERT_FALSE(cpus.empty());
  const absl::StatusOr<CpuSample> a = SampleCpu(cpus);
  ASSERT_TRUE(a.ok()) << a.status();
  // Burn about 0.4 s of this thread's CPU time (more wall time under load).
  volatile double sink = 0;
  const auto start = std::chrono::steady_clock::now();
  while (std::chrono::steady_clock::now() - start < std::chrono::milliseconds(400)) sink += 1;
  const absl::StatusOr<CpuSample> b = SampleCpu(cpus);
  ASSERT_TRUE(b.ok()) << b.status();
  const double self = b->self_s - a->self_s, busy = b->cores_busy_s - a->cores_busy_s;
  EXPECT_GE(b->wall_s - a->wall_s, 0.4);
  EXPECT_GT(self, 0.05);  // at least a share of the 0.4 s, loaded as the machine may be
  EXPECT_LE(self, b->wall_s - a->wall_s + 0.05);
  // This thread ran on those cores, so their busy time holds its time (clock ticks: 10 ms).
  EXPECT_GE(busy, self - 0.03);
  EXPECT_EQ(SampleCpu({}).status().code(), absl::StatusCode::kUnavailable);
}

}  // namespace
}  // namespace don::training
