#pragma once
// Training threads that give way to other processes' load.
//
// Why: a training step runs OpenMP parallel regions whose barriers wait for every thread. When
// another process keeps one of the cores busy, the training thread that shares that core runs
// a fraction of the time (the server's training jobs run at nice +10, server/thread_priority.h)
// and every barrier waits for it: measured on the 2 cores, a server job of cpu-default went
// from 9.4 to 0.17 steps/s beside one busy nice-0 process, while the same job on one thread ran
// 6.0 steps/s beside it (6.5 quiet). OMP_WAIT_POLICY=passive gave 1.7 busy but cost 15% quiet.
//
// How: every window_s of training, the CPU time the processes other than this one used on the
// cores this process may run on (/proc/stat's per-CPU busy time minus /proc/self/stat's) says
// how many cores are free; the training then uses that many threads, rounded, at least 1 and
// at most max_threads. A change needs two windows in a row that agree, so a short burst
// elsewhere does not move it. On a quiet machine it stays at max_threads and the run is the
// same as without it; under load the thread count can change mid-run, and the floating-point
// results then differ from a quiet run's in the last bits (reductions split differently).
// Not counted: a CPU quota of a cgroup (docker --cpus) without other processes in sight.
//
// Not thread-safe: one per training loop, called from the thread that runs the steps.

#include <functional>
#include <vector>

#include "absl/status/statusor.h"

namespace don::training {

/// CPU time at one moment: busy time of the cores in `cpus` (all processes), this process's
/// own CPU time (all its threads), and a monotonic clock; seconds.
struct CpuSample {
  double cores_busy_s = 0;
  double self_s = 0;
  double wall_s = 0;
};

/// The cores this process may run on (sched_getaffinity), for SampleCpu.
std::vector<int> AllowedCpus();

/// Reads /proc/stat and /proc/self/stat. UNAVAILABLE when they cannot be read or parsed.
absl::StatusOr<CpuSample> SampleCpu(const std::vector<int>& cpus);

/// The threads to run between samples a and b: the cores others left free over that window
/// (cores - (busy - self) / wall), rounded to the nearest whole core, in [1, max_threads].
int ThreadsForLoad(const CpuSample& a, const CpuSample& b, int cores, int max_threads);

class ThreadGovernor {
 public:
  using Sampler = std::function<absl::StatusOr<CpuSample>()>;

  /// Samples this process's CPUs (SampleCpu over AllowedCpus). max_threads >= 1; with 1, or
  /// when /proc cannot be read, it never changes anything.
  explicit ThreadGovernor(int max_threads, double window_s = 2.0);
  /// With its own sampler over `cores` cores (tests).
  ThreadGovernor(int max_threads, int cores, Sampler sample, double window_s);

  /// Call after each step (it samples the CPU each time: tens of microseconds). Returns the
  /// thread count to use for the next step (max_threads at first); it changes at most once
  /// per window.
  int Update();

  int threads() const { return threads_; }
  /// How many times the count changed.
  int changes() const { return changes_; }

 private:
  int max_threads_;
  int cores_;
  Sampler sample_;
  double window_s_;
  bool enabled_ = false;
  CpuSample window_start_;
  int threads_;
  int pending_ = -1;  // the last window's count, when it differs from threads_
  int changes_ = 0;
};

}  // namespace don::training
