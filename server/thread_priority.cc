#include "server/thread_priority.h"

#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>

#include "absl/strings/str_cat.h"

namespace don::server {
namespace {

id_t ThreadId() { return static_cast<id_t>(syscall(SYS_gettid)); }

int NiceOf(id_t id) {
  errno = 0;
  const int nice = getpriority(PRIO_PROCESS, id);
  return errno == 0 ? nice : 0;
}

}  // namespace

absl::Status LowerThreadPriority(int increment) {
  if (increment < 0 || increment > 19) {
    return absl::InvalidArgumentError(
        absl::StrCat("nice increment ", increment, " is outside [0, 19]"));
  }
  // The process id names the main thread, whose nice value is the process's own.
  const int target = std::min(19, NiceOf(static_cast<id_t>(getpid())) + increment);
  if (ThreadNice() >= target) return absl::OkStatus();
  // PRIO_PROCESS with a thread id sets that one thread's nice value on Linux.
  if (setpriority(PRIO_PROCESS, ThreadId(), target) != 0) {
    return absl::InternalError(
        absl::StrCat("setpriority(thread, ", target, "): ", std::strerror(errno)));
  }
  return absl::OkStatus();
}

int ThreadNice() { return NiceOf(ThreadId()); }

}  // namespace don::server
