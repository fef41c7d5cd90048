#pragma once
// Process-wide memory allocator policy for binaries that run the descriptor network.
//
// Fresh memory is expensive on this VM (first touch costs ~11 us per 4 KiB page, DESIGN.md
// "Build facts measured"). glibc malloc serves every block of 128 KiB or more with its own mmap
// and unmaps it on free, so each network step page-faults its activations in again (about 180k
// faults per cpu-default inference at 320x240). The policy keeps freed memory in the heap
// instead, for reuse by the next step: no mmap for large blocks, and no trimming of the heap top
// below 1 GiB. (Linking tcmalloc, or LD_PRELOAD=libtcmalloc.so.4, has the same effect; when
// tcmalloc is the process's allocator the glibc settings are simply unused.)
//
// One arena for every thread as well: a thread other than the main one otherwise allocates from
// an arena of its own, whose 64 MiB heaps glibc unmaps as soon as one is wholly free, whatever
// the trim threshold. A training job on a server's job thread then page-faulted its activations
// in again every step: 3.3 M faults in 500 steps against 0.19 M with one arena, and 5.5 against
// 9.1 steps/s (docs/results.md, "Training inside the server"). The threads that allocate much
// (a training job, the descriptor batcher, a grasp's planner) are few on these 2 cores, so the
// one arena's lock costs nothing measurable.

namespace don::common {

/// Applies the caching malloc policy (mallopt M_MMAP_MAX = 0, M_TRIM_THRESHOLD = 1 GiB,
/// M_ARENA_MAX = 1). Call once at the start of main(), before threads start; later calls are
/// harmless. Memory freed by the program stays mapped by the process (its resident size is its
/// peak, not its current use).
void UseCachingMallocPolicy();

}  // namespace don::common
