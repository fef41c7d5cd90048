#include "server/resource_names.h"

#include <algorithm>
#include <random>

#include "absl/strings/escaping.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"

namespace don::server {

absl::Status ValidateId(const std::string& id, const std::string& field) {
  if (id.empty()) return absl::InvalidArgumentError(absl::StrCat(field, ": id is empty"));
  if (id.size() > 64) {
    return absl::InvalidArgumentError(
        absl::StrFormat("%s: id has %d characters, at most 64 allowed", field, id.size()));
  }
  for (size_t i = 0; i < id.size(); ++i) {
    const char c = id[i];
    const bool alnum = (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9');
    if (!alnum && !(i > 0 && (c == '-' || c == '_'))) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "%s: invalid id \"%s\" (use 1-64 characters of [a-z0-9_-], starting with a letter "
          "or digit)",
          field, absl::CHexEscape(id)));
    }
  }
  return absl::OkStatus();
}

absl::StatusOr<std::string> ParseName(const std::string& name, const std::string& collection,
                                      const std::string& field) {
  if (name.empty()) {
    return absl::InvalidArgumentError(
        absl::StrFormat("%s is required (\"%s/{id}\")", field, collection));
  }
  const std::string prefix = absl::StrCat(collection, "/");
  if (name.substr(0, prefix.size()) != prefix) {
    return absl::InvalidArgumentError(absl::StrFormat("%s: \"%s\" is not a %s name (\"%s{id}\")",
                                                      field, absl::CHexEscape(name), collection,
                                                      prefix));
  }
  const std::string id = name.substr(prefix.size());
  if (absl::Status status = ValidateId(id, field); !status.ok()) return status;
  return std::string(id);
}

std::string MakeName(const std::string& collection, const std::string& id) {
  return absl::StrCat(collection, "/", id);
}

std::optional<int64_t> ParseDecimal(const std::string& text, int max_digits) {
  if (text.empty() || static_cast<int>(text.size()) > std::min(max_digits, 18)) {
    return std::nullopt;
  }
  int64_t value = 0;
  for (const char c : text) {
    if (c < '0' || c > '9') return std::nullopt;
    value = value * 10 + (c - '0');
  }
  return value;
}

namespace {
// Seeded with 256 bits from the OS, not one 32-bit word: threads of servers that share a job
// store or a data directory then draw from independent streams (ids must never collide).
std::mt19937_64 SeededGenerator() {
  std::random_device device;
  std::seed_seq seed{device(), device(), device(), device(),
                     device(), device(), device(), device()};
  return std::mt19937_64(seed);
}
}  // namespace

std::string NewId() {
  static thread_local std::mt19937_64 rng = SeededGenerator();
  return absl::StrFormat("%016x", rng());
}

}  // namespace don::server
