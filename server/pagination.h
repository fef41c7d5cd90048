#pragma once
// page_size / page_token for list calls. Lists are ordered newest first by the store's
// insertion sequence; a page token is an opaque, web-safe encoding of the last sequence served.

#include <cstdint>
#include <string>

#include "absl/status/statusor.h"

namespace don::server {

struct PageRequest {
  int limit = 50;               ///< rows to return
  int64_t before_sequence = 0;  ///< 0: from the newest
};

constexpr int kDefaultPageSize = 50;
constexpr int kMaxPageSize = 1000;

/// INVALID_ARGUMENT naming page_size (negative) or page_token (not one the server issued).
/// page_size 0 means the default; above the maximum it is clamped.
absl::StatusOr<PageRequest> ParsePageRequest(int page_size, const std::string& page_token);

/// The token that continues after the row with `last_sequence`.
std::string NextPageToken(int64_t last_sequence);

}  // namespace don::server
