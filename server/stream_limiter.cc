#include "server/stream_limiter.h"

#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"

namespace don::server {

absl::Status ValidateStreamLimits(const StreamLimits& limits) {
  if (limits.max_streams < 1 || limits.max_streams > 10000) {
    return absl::InvalidArgumentError(absl::StrCat(
        "--max_watch_streams is ", limits.max_streams, "; it must be in [1, 10000]"));
  }
  if (limits.max_streams_per_client < 1 || limits.max_streams_per_client > 10000) {
    return absl::InvalidArgumentError(
        absl::StrCat("--max_watch_streams_per_client is ", limits.max_streams_per_client,
                     "; it must be in [1, 10000]"));
  }
  return absl::OkStatus();
}

StreamLimiter::StreamLimiter(const StreamLimits& limits) : limits_(limits) {
  DON_CHECK(ValidateStreamLimits(limits).ok());
}

std::string StreamLimiter::ClientOf(const std::string& peer) {
  if (peer.rfind("ipv4:", 0) != 0 && peer.rfind("ipv6:", 0) != 0) return peer;
  const size_t colon = peer.rfind(':');
  return colon > 4 ? peer.substr(0, colon) : peer;
}

absl::StatusOr<StreamLimiter::Slot> StreamLimiter::Acquire(const std::string& peer) {
  const std::string client = ClientOf(peer);
  std::lock_guard<std::mutex> lock(mutex_);
  const auto found = open_.find(client);
  const int open_by_client = found == open_.end() ? 0 : found->second;
  if (open_by_client >= limits_.max_streams_per_client) {
    return absl::ResourceExhaustedError(absl::StrCat(
        client, " already has ", open_by_client,
        " watch streams open (WatchJob and WatchTraining), the most one client may "
        "(--max_watch_streams_per_client=",
        limits_.max_streams_per_client, "); close one (or poll GetJob) and try again"));
  }
  if (open_total_ >= limits_.max_streams) {
    return absl::ResourceExhaustedError(absl::StrCat(
        "the server already has ", open_total_,
        " watch streams open (WatchJob and WatchTraining), the most it serves at once "
        "(--max_watch_streams=",
        limits_.max_streams, "); poll GetJob or try again later"));
  }
  ++open_[client];
  ++open_total_;
  return Slot(this, client);
}

int StreamLimiter::open() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return open_total_;
}

int StreamLimiter::open(const std::string& peer) const {
  std::lock_guard<std::mutex> lock(mutex_);
  const auto found = open_.find(ClientOf(peer));
  return found == open_.end() ? 0 : found->second;
}

void StreamLimiter::Release(const std::string& client) {
  std::lock_guard<std::mutex> lock(mutex_);
  const auto found = open_.find(client);
  DON_CHECK(found != open_.end());  // a slot releases only what it acquired
  --open_total_;
  if (--found->second <= 0) open_.erase(found);
}

}  // namespace don::server
