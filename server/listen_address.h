#pragma once
// The addresses the server listens on (--address, --metrics_address): parsed strictly, once,
// before anything binds, and classified as loopback or not.
//
// Accepted: HOST:PORT with HOST an IPv4 address, a name ("localhost") or empty (all interfaces),
// [IPv6]:PORT, and PORT decimal digits in [0, 65535] (0: any free port). Anything else
// ("127.0.0.1:99999", "127.0.0.1:+1", "127.0.0.1: 1", "127.0.0.1", "::1:80") is INVALID_ARGUMENT
// naming `flag` and the value. gRPC's own parser would otherwise take 99999 modulo 65536.

#include <string>

#include "absl/status/statusor.h"

namespace don::server {

struct ListenAddress {
  std::string host;  ///< without brackets; empty: all interfaces
  int port = 0;      ///< 0: any free port
  /// Whether only this machine can connect: 127.0.0.0/8, ::1 or "localhost".
  bool loopback = false;
};

/// `flag` names the option in messages ("--address").
absl::StatusOr<ListenAddress> ParseListenAddress(const std::string& address,
                                                 const std::string& flag);

}  // namespace don::server
