#pragma once
// Work on a thread of its own, so that the OpenMP worker pool it starts ends with it.
//
// Why: libgomp (LibTorch's intra-op threads, Open3D's fusion, PCL's normals) keeps, for every
// thread that ever started a parallel region, a pool of idle worker threads, and counts all of
// them against the CPUs. Once more such threads exist than cores, every team's barriers stop
// spinning after about a thousand iterations and sleep on a futex (libgomp's throttled spin
// count), so each of a training step's many barriers costs a wake-up. A training job in a server
// whose job workers had processed scenes before spent a fifth of its time asleep in them
// (docs/results.md, "Training inside the server"). The server's long-lived threads (job workers,
// the descriptor batcher, the RPC that plans a grasp) therefore run each job, batch and grasp on
// a fresh thread: its pool lives while the work runs. When two such pieces of work do run at
// once, the cores are oversubscribed and sleeping barriers are what should happen.
//
// The calling thread's OpenMP thread count (omp_set_num_threads is per thread in libgomp) and
// Linux nice value (inherited by new threads) carry over. Starting a thread costs tens of
// microseconds, nothing against a forward pass or a job.

#include "absl/functional/function_ref.h"

namespace don::common {

/// Runs `work` on a new thread and waits for it. An exception `work` throws is rethrown here.
void RunOnFreshThread(absl::FunctionRef<void()> work);

}  // namespace don::common
