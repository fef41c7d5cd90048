#include "server/pagination.h"

#include <algorithm>

#include "absl/strings/escaping.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"

namespace don::server {

constexpr char kTokenPrefix[] = "before:";

absl::StatusOr<PageRequest> ParsePageRequest(int page_size, const std::string& page_token) {
  if (page_size < 0) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "page_size is %d; it must be >= 0 (0 = default %d)", page_size, kDefaultPageSize));
  }
  PageRequest page;
  page.limit = page_size == 0 ? kDefaultPageSize : std::min(page_size, kMaxPageSize);
  if (page_token.empty()) return page;
  std::string decoded;
  int64_t sequence = 0;
  const std::string prefix = kTokenPrefix;
  if (!absl::WebSafeBase64Unescape(page_token, &decoded) ||
      decoded.compare(0, prefix.size(), prefix) != 0 ||
      !absl::SimpleAtoi(decoded.substr(prefix.size()), &sequence) || sequence <= 0) {
    return absl::InvalidArgumentError(
        "page_token is not a token this server issued (pass next_page_token back unchanged)");
  }
  page.before_sequence = sequence;
  return page;
}

std::string NextPageToken(int64_t last_sequence) {
  return absl::WebSafeBase64Escape(absl::StrCat(kTokenPrefix, last_sequence));
}

}  // namespace don::server
