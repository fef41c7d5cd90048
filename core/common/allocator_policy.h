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

namespace don::common {

/// Applies the caching malloc policy (mallopt M_MMAP_MAX = 0, M_TRIM_THRESHOLD = 1 GiB). Call
/// once at the start of main(), before threads start; later calls are harmless. Memory freed by
/// the program stays mapped by the process (its resident size is its peak, not its current use).
void UseCachingMallocPolicy();

}  // namespace don::common
