#pragma once
// Work whose OpenMP worker pool ends with it, on the calling thread.
//
// Why: libgomp (LibTorch's intra-op threads, Open3D's fusion, PCL's normals) keeps, for every
// thread that ever started a parallel region, a pool of idle worker threads, and counts all of
// them against the CPUs. Once more such threads exist than cores, every team's barriers stop
// spinning after about a thousand iterations and sleep on a futex (libgomp's throttled spin
// count), so each of a training step's many barriers costs a wake-up. A training job in a server
// whose job workers had processed scenes before spent a fifth of its time asleep in them
// (docs/results.md, "Training inside the server"). The server's long-lived threads (job workers,
// the descriptor batcher, the RPC that plans a grasp) therefore release their pool after each
// job, batch and grasp (omp_pause_resource_all, OpenMP 5.0, soft pause: libgomp ends the
// calling thread's pool). When two such pieces of work do run at once, the cores are
// oversubscribed and sleeping barriers are what should happen.
//
// On the calling thread, not a fresh one (as before): LibTorch's oneDNN keeps its compiled
// convolution primitives per thread, so a forward pass on a new thread compiles them again
// (with Debian's PyTorch, a bf16 stack of 8 convolutions at 160x120: 38-41 ms on a fresh thread
// each time against 19-20 ms on one thread; the one-at-a-time descriptor path lost a fifth of
// its calls/s to that, docs/results.md "Dynamic batching"). A new pool costs one thread start
// per worker, tens of microseconds.

#include "absl/functional/function_ref.h"

namespace don::common {

/// Runs `work` here, then ends the OpenMP worker pool this thread holds (also when `work`
/// throws; the exception propagates). Inside a parallel region, or without an OpenMP runtime in
/// the process, only runs `work`.
void RunReleasingOpenMpPool(absl::FunctionRef<void()> work);

}  // namespace don::common
