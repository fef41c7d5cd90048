#pragma once
// Caps on the server-streaming watch calls (JobService.WatchJob, TrainingService.WatchTraining):
// each open stream holds a gRPC server thread for as long as the client keeps it, so without a
// cap a client could hold hundreds of threads (issue 30: 256 streams took the server from 20 to
// 275 threads).
//
// Two caps, both checked when a stream opens: the streams of the whole server, and those of one
// client. A client is its host as gRPC reports the peer ("ipv4:10.0.0.7", without the port), so
// more connections do not raise its cap; clients behind one NAT share it.
//
// Thread-safe.

#include <map>
#include <mutex>
#include <string>

#include "absl/status/statusor.h"

namespace don::server {

struct StreamLimits {
  /// Open streams of the whole server (--max_watch_streams), in [1, 10000].
  int max_streams = 64;
  /// Open streams of one client host (--max_watch_streams_per_client), in [1, 10000].
  int max_streams_per_client = 16;
};

/// INVALID_ARGUMENT naming the flag and its value when a limit is out of its range.
absl::Status ValidateStreamLimits(const StreamLimits& limits);

class StreamLimiter {
 public:
  /// `limits` must pass ValidateStreamLimits.
  explicit StreamLimiter(const StreamLimits& limits);

  /// Holds one stream's place until destroyed.
  class Slot {
   public:
    Slot(Slot&& other) noexcept : limiter_(other.limiter_), client_(std::move(other.client_)) {
      other.limiter_ = nullptr;
    }
    Slot& operator=(Slot&&) = delete;
    ~Slot() {
      if (limiter_ != nullptr) limiter_->Release(client_);
    }

   private:
    friend class StreamLimiter;
    Slot(StreamLimiter* limiter, std::string client)
        : limiter_(limiter), client_(std::move(client)) {}
    StreamLimiter* limiter_;
    std::string client_;
  };

  /// A place for a stream of `peer` (grpc::ServerContext::peer()), or RESOURCE_EXHAUSTED
  /// naming the cap reached, its flag and its value.
  absl::StatusOr<Slot> Acquire(const std::string& peer);

  /// Streams open now (the whole server; one client).
  int open() const;
  int open(const std::string& peer) const;

  /// "ipv4:127.0.0.1:5555" -> "ipv4:127.0.0.1", "ipv6:[::1]:5555" -> "ipv6:[::1]"; other forms
  /// (unix sockets) as they are.
  static std::string ClientOf(const std::string& peer);

 private:
  void Release(const std::string& client);

  const StreamLimits limits_;
  mutable std::mutex mutex_;
  int open_total_ = 0;
  std::map<std::string, int> open_;  // client -> open streams (> 0)
};

}  // namespace don::server
