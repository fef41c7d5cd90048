#include "core/training/thread_governor.h"

#include <sched.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <fstream>
#include <set>
#include <sstream>
#include <string>
#include <utility>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"

namespace don::training {

std::vector<int> AllowedCpus() {
  std::vector<int> cpus;
  cpu_set_t set;
  CPU_ZERO(&set);
  if (sched_getaffinity(0, sizeof(set), &set) == 0) {
    for (int cpu = 0; cpu < CPU_SETSIZE; ++cpu) {
      if (CPU_ISSET(cpu, &set)) cpus.push_back(cpu);
    }
  }
  return cpus;
}

absl::StatusOr<CpuSample> SampleCpu(const std::vector<int>& cpus) {
  const double tick = static_cast<double>(sysconf(_SC_CLK_TCK));
  if (tick <= 0) return absl::UnavailableError("no clock tick (sysconf _SC_CLK_TCK)");
  CpuSample sample;
  sample.wall_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
  const std::set<int> wanted(cpus.begin(), cpus.end());
  std::ifstream stat("/proc/stat");
  if (!stat) return absl::UnavailableError("cannot read /proc/stat");
  std::string line;
  int found = 0;
  while (std::getline(stat, line)) {
    // "cpuN user nice system idle iowait irq softirq steal guest guest_nice" (clock ticks);
    // guest time is inside user time already.
    if (line.size() < 4 || line.compare(0, 3, "cpu") != 0 || line[3] == ' ') continue;
    const std::vector<std::string> fields = absl::StrSplit(line, ' ', absl::SkipEmpty());
    int cpu = -1;
    if (fields.size() < 9 || !absl::SimpleAtoi(fields[0].substr(3), &cpu)) {
      return absl::UnavailableError(absl::StrCat("cannot parse /proc/stat: ", line));
    }
    if (!wanted.count(cpu)) continue;
    double busy = 0;
    for (int i : {1, 2, 3, 6, 7, 8}) {  // user nice system irq softirq steal
      double ticks = 0;
      if (!absl::SimpleAtod(fields[i], &ticks)) {
        return absl::UnavailableError(absl::StrCat("cannot parse /proc/stat: ", line));
      }
      busy += ticks;
    }
    sample.cores_busy_s += busy / tick;
    ++found;
  }
  if (found != static_cast<int>(wanted.size()) || found == 0) {
    return absl::UnavailableError("/proc/stat lacks some of this process's CPUs");
  }
  std::ifstream self("/proc/self/stat");
  std::stringstream text;
  text << self.rdbuf();
  const std::string s = text.str();
  // "pid (comm) state ppid ...": comm may hold spaces; utime and stime are the 12th and 13th
  // fields after it.
  const size_t close = s.rfind(')');
  if (close == std::string::npos) return absl::UnavailableError("cannot parse /proc/self/stat");
  const std::vector<std::string> fields =
      absl::StrSplit(s.substr(close + 1), ' ', absl::SkipEmpty());
  double utime = 0, stime = 0;
  if (fields.size() < 13 || !absl::SimpleAtod(fields[11], &utime) ||
      !absl::SimpleAtod(fields[12], &stime)) {
    return absl::UnavailableError("cannot parse /proc/self/stat");
  }
  sample.self_s = (utime + stime) / tick;
  return sample;
}

int ThreadsForLoad(const CpuSample& a, const CpuSample& b, int cores, int max_threads) {
  const double wall = b.wall_s - a.wall_s;
  if (wall <= 0 || cores < 1) return std::max(1, max_threads);
  const double others =
      std::max(0.0, (b.cores_busy_s - a.cores_busy_s) - (b.self_s - a.self_s)) / wall;
  const int free_cores = static_cast<int>(std::floor(cores - others + 0.5));
  return std::clamp(free_cores, 1, std::max(1, max_threads));
}

ThreadGovernor::ThreadGovernor(int max_threads, double window_s)
    : ThreadGovernor(
          max_threads, static_cast<int>(AllowedCpus().size()),
          [cpus = AllowedCpus()] { return SampleCpu(cpus); }, window_s) {}

ThreadGovernor::ThreadGovernor(int max_threads, int cores, Sampler sample, double window_s)
    : max_threads_(std::max(1, max_threads)),
      cores_(cores),
      sample_(std::move(sample)),
      window_s_(window_s),
      threads_(max_threads_) {
  if (max_threads_ < 2 || cores_ < 1 || !sample_) return;
  absl::StatusOr<CpuSample> start = sample_();
  if (!start.ok()) return;
  window_start_ = *start;
  enabled_ = true;
}

int ThreadGovernor::Update() {
  if (!enabled_) return threads_;
  absl::StatusOr<CpuSample> now = sample_();
  if (!now.ok()) {
    enabled_ = false;  // /proc went away: keep the count as it is
    return threads_;
  }
  if (now->wall_s - window_start_.wall_s < window_s_) return threads_;
  const int wanted = ThreadsForLoad(window_start_, *now, cores_, max_threads_);
  window_start_ = *now;
  if (wanted == threads_) {
    pending_ = -1;
  } else if (wanted == pending_) {
    threads_ = wanted;
    pending_ = -1;
    ++changes_;
  } else {
    pending_ = wanted;
  }
  return threads_;
}

}  // namespace don::training
