#pragma once
// CPU priority of the server's background work: the training lane's worker threads run at a
// higher nice value than the threads that serve interactive calls, so that on a small machine
// (2 cores here) training takes the CPU only when descriptor, match and grasp calls leave it
// free. Linux applies nice values per thread, and threads inherit the value of the thread that
// creates them, so LibTorch's OpenMP workers started by a training thread run at its priority.
//
// Thread-safe (acts on the calling thread only).

#include "absl/status/status.h"

namespace don::server {

/// Makes the calling thread `increment` (0..19) nice levels nicer than the process's main
/// thread, capped at 19; a thread already that nice is left alone, so repeated calls are
/// harmless. Raising a nice value needs no privilege; lowering it again would, so call it only
/// on threads that stay background threads (the job queue's training workers).
absl::Status LowerThreadPriority(int increment);

/// The calling thread's nice value.
int ThreadNice();

}  // namespace don::server
