#include "server/listen_address.h"

#include <arpa/inet.h>

#include <optional>

#include "absl/strings/ascii.h"
#include "absl/strings/str_cat.h"
#include "server/resource_names.h"

namespace don::server {

absl::StatusOr<ListenAddress> ParseListenAddress(const std::string& address,
                                                 const std::string& flag) {
  const auto invalid = [&](const std::string& why) {
    return absl::InvalidArgumentError(absl::StrCat(flag, "=", address, ": ", why));
  };
  const size_t colon = address.rfind(':');
  if (colon == std::string::npos) return invalid("give HOST:PORT (e.g. 127.0.0.1:50051)");
  ListenAddress parsed;
  parsed.host = address.substr(0, colon);
  const std::string port = address.substr(colon + 1);
  const std::optional<int64_t> number = ParseDecimal(port, 5);
  if (!number) return invalid(absl::StrCat("port \"", port, "\" is not a number in [0, 65535]"));
  parsed.port = static_cast<int>(*number);
  if (parsed.port > 65535) {
    return invalid(absl::StrCat("port ", parsed.port, " is outside [0, 65535]"));
  }
  if (!parsed.host.empty() && parsed.host.front() == '[') {
    if (parsed.host.back() != ']') return invalid("an IPv6 host needs a closing ]");
    parsed.host = parsed.host.substr(1, parsed.host.size() - 2);
    in6_addr v6{};
    if (inet_pton(AF_INET6, parsed.host.c_str(), &v6) != 1) {
      return invalid(absl::StrCat("\"", parsed.host, "\" is not an IPv6 address"));
    }
    parsed.loopback = IN6_IS_ADDR_LOOPBACK(&v6);
    return parsed;
  }
  if (parsed.host.find(':') != std::string::npos) {
    return invalid("write an IPv6 host in brackets: [::1]:PORT");
  }
  for (const char c : parsed.host) {
    if (!(absl::ascii_isalnum(static_cast<unsigned char>(c)) || c == '.' || c == '-')) {
      return invalid(absl::StrCat("host \"", parsed.host, "\" has a character '", std::string(1, c),
                                  "' that no host name or address has"));
    }
  }
  in_addr v4{};
  if (inet_pton(AF_INET, parsed.host.c_str(), &v4) == 1) {
    parsed.loopback = (ntohl(v4.s_addr) >> 24) == 127;
  } else {
    parsed.loopback = absl::AsciiStrToLower(parsed.host) == "localhost";
  }
  return parsed;
}

}  // namespace don::server
