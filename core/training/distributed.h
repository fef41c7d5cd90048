#pragma once
// Data-parallel training over Gloo: c10d's ProcessGroupGloo and TCPStore from Debian's libtorch
// 1.13, which has no C++ DistributedDataParallel, so the trainer averages the gradients itself.
//
// N processes ("ranks") train one network. Each rank samples its own pairs (pair k of a step is
// drawn from a seed of (seed, step, k), and rank r draws pairs r*P .. r*P + P - 1 of the step's
// global batch of N*P), runs forward and backward on them, and then the ranks average their
// gradients: one all-reduce of one flat fp32 bucket per step (under bf16 autocast the master
// weights and so the gradients are fp32 too), divided by N. Every rank then takes the same
// optimizer step, so the ranks stay identical without exchanging weights. The mean of the
// ranks' gradients of their mean pair losses is the gradient of the mean loss over all N*P
// pairs: N ranks of P pairs train like one process of N*P pairs, except that BatchNorm
// normalises over each rank's own 2P images (as PyTorch's DDP does without SyncBatchNorm).
//
// Rendezvous: rank 0 hosts a TCP store on HOST:PORT (listening on PORT); the other ranks
// connect to it, and through it the ranks exchange the addresses of their Gloo connections.
// A Gloo connection binds to HOST itself when HOST is a loopback address (one machine), else to
// the network interface named by GLOO_SOCKET_IFNAME or to the address this machine's hostname
// resolves to.
//
// Timeouts: the rendezvous (every rank must arrive within timeout_s) and every collective
// (broadcast, all-reduce) have the same timeout. A rank that dies closes its connections, and
// the others' next collective fails at once with UNAVAILABLE naming the operation and step; a
// rank that hangs makes it fail after timeout_s with DEADLINE_EXCEEDED. Either way no rank
// hangs; rank 0's last checkpoint is where a restarted run resumes.
//
// A DataParallelGroup is used by one thread at a time (collectives must be called in the same
// order on every rank).

#include <memory>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace at {
class Tensor;
}  // namespace at

namespace don::training {

struct DistributedOptions {
  int world_size = 1;      ///< processes training together; 1: no group, no network
  int rank = 0;            ///< this process, 0 .. world_size - 1; rank 0 writes the outputs
  std::string rendezvous;  ///< "HOST:PORT" of rank 0's TCP store (needed when world_size > 1)
  double timeout_s = 60;   ///< the rendezvous and each collective, seconds
};

/// Checks world_size >= 1, 0 <= rank < world_size, timeout_s > 0 and, for world_size > 1, a
/// HOST:PORT rendezvous.
absl::Status ValidateDistributedOptions(const DistributedOptions& options);

struct RendezvousAddress {
  std::string host;
  int port = 0;
};

/// Parses "HOST:PORT" (HOST a name or IPv4 address, or [IPv6]); PORT in 1..65535.
absl::StatusOr<RendezvousAddress> ParseRendezvous(const std::string& text);

/// The ranks of one data-parallel run, connected.
class DataParallelGroup {
 public:
  /// Meets the other ranks at options.rendezvous (blocking up to options.timeout_s) and connects
  /// to each of them. Needs world_size > 1.
  static absl::StatusOr<std::unique_ptr<DataParallelGroup>> Create(
      const DistributedOptions& options);
  ~DataParallelGroup();
  DataParallelGroup(const DataParallelGroup&) = delete;
  DataParallelGroup& operator=(const DataParallelGroup&) = delete;

  int rank() const;
  int world_size() const;

  /// Overwrites every rank's tensors with rank 0's, in place (parameters, buffers). Fails on
  /// every rank, naming `what`, when the ranks' lists differ in count or sizes.
  absl::Status Broadcast(const std::vector<at::Tensor>& tensors, const std::string& what);

  /// Rank 0's bytes on every rank (serialised optimizer state); also a way to agree on a value.
  absl::Status BroadcastBytes(std::string* bytes, const std::string& what);

  /// Averages the gradients of `parameters` over the ranks (in place, one flat fp32 all-reduce)
  /// and, in the same all-reduce, the values in `statistics` (the step's loss terms). A
  /// parameter without a gradient contributes zeros. `step` is only for error messages.
  absl::Status AverageGradients(const std::vector<at::Tensor>& parameters,
                                std::vector<double>* statistics, int step);

  /// Seconds this rank spent in AverageGradients' all-reduce so far (waiting for the slowest
  /// rank included), and the bytes one all-reduce sends through it (the bucket: 4 per value).
  double allreduce_seconds() const;
  int64_t bucket_bytes() const;

 private:
  struct Impl;
  explicit DataParallelGroup(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace don::training
