#pragma once
// Small status-propagation macros (the Abseil in Debian 12 ships none).
//
//   DON_RETURN_IF_ERROR(DoThing());
//   DON_ASSIGN_OR_RETURN(auto value, ComputeValue());

#include <utility>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

#define DON_STATUS_CONCAT_INNER(a, b) a##b
#define DON_STATUS_CONCAT(a, b) DON_STATUS_CONCAT_INNER(a, b)

#define DON_RETURN_IF_ERROR(expr)                 \
  do {                                            \
    ::absl::Status don_status_ = (expr);          \
    if (!don_status_.ok()) return don_status_;    \
  } while (false)

#define DON_ASSIGN_OR_RETURN(lhs, expr) \
  DON_ASSIGN_OR_RETURN_IMPL(DON_STATUS_CONCAT(don_statusor_, __LINE__), lhs, expr)

#define DON_ASSIGN_OR_RETURN_IMPL(statusor, lhs, expr) \
  auto statusor = (expr);                              \
  if (!statusor.ok()) return statusor.status();        \
  lhs = std::move(statusor).value()

/// Checks an internal invariant; a failure is a bug, so it aborts loudly.
#define DON_CHECK(cond)                                                             \
  do {                                                                              \
    if (!(cond)) ::don::internal::CheckFailed(#cond, __FILE__, __LINE__);           \
  } while (false)

namespace don::internal {
[[noreturn]] void CheckFailed(const char* condition, const char* file, int line);
}  // namespace don::internal
