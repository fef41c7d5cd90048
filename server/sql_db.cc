#include "server/sql_db.h"

#include "core/common/status_macros.h"

namespace don::server {

int64_t SqlInt(const SqlValue& value) {
  if (std::holds_alternative<std::nullptr_t>(value)) return 0;
  DON_CHECK(std::holds_alternative<int64_t>(value));
  return std::get<int64_t>(value);
}

double SqlDouble(const SqlValue& value) {
  if (std::holds_alternative<std::nullptr_t>(value)) return 0.0;
  if (const auto* v = std::get_if<int64_t>(&value)) return static_cast<double>(*v);
  DON_CHECK(std::holds_alternative<double>(value));
  return std::get<double>(value);
}

std::string SqlText(const SqlValue& value) {
  if (std::holds_alternative<std::nullptr_t>(value)) return "";
  DON_CHECK(std::holds_alternative<std::string>(value));
  return std::get<std::string>(value);
}

}  // namespace don::server
