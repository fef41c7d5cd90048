#pragma once
// Resource names and ids: `scenes/{id}`, `jobs/{id}`.
//
// An id is 1-64 characters of [a-z0-9_-] starting with a letter or digit. That excludes '/',
// '.', and everything else a path could use to leave its folder, so an id can be joined to a
// data-directory path safely once it has passed ValidateId.

#include <cstdint>
#include <optional>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace don::server {

/// OK when `id` is a valid resource id; otherwise INVALID_ARGUMENT naming `field`.
absl::Status ValidateId(const std::string& id, const std::string& field);

/// Parses "<collection>/<id>" (e.g. collection "jobs"), returning the id. INVALID_ARGUMENT
/// naming `field` if the name is empty, has another collection, or an invalid id.
absl::StatusOr<std::string> ParseName(const std::string& name, const std::string& collection,
                                      const std::string& field);

/// "<collection>/<id>".
std::string MakeName(const std::string& collection, const std::string& id);

/// `text` as a non-negative decimal number of at most `max_digits` (<= 18) digits: ASCII digits
/// and nothing else, so "+1", " 1", "1 ", "-0", "0x10" and "" are not numbers (absl::SimpleAtoi
/// and std::stoi take the first three). nullopt otherwise. Leading zeros are digits like others.
std::optional<int64_t> ParseDecimal(const std::string& text, int max_digits);

/// A fresh random id: 16 lowercase hex digits (64 random bits, from a per-thread generator
/// seeded with 256 bits of OS entropy).
std::string NewId();

}  // namespace don::server
