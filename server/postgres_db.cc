#include "server/postgres_db.h"

#include <cstdlib>

#include "absl/strings/numbers.h"
#include "absl/strings/str_format.h"
#include "core/common/status_macros.h"
#include "server/pg_connection.h"

namespace don::server {
namespace {

// Type OIDs (PostgreSQL's pg_type.dat).
constexpr unsigned kBool = 16, kInt8 = 20, kInt2 = 21, kInt4 = 23, kFloat4 = 700,
                   kFloat8 = 701, kNumeric = 1700;

SqlValue FromText(const std::string& text, unsigned type) {
  switch (type) {
    case kBool:
      return static_cast<int64_t>(text == "t");
    case kInt8:
    case kInt2:
    case kInt4: {
      int64_t value = 0;
      if (!absl::SimpleAtoi(text, &value)) return nullptr;  // NULL
      return value;
    }
    case kFloat4:
    case kFloat8:
    case kNumeric:
      if (text.empty()) return nullptr;
      return std::strtod(text.c_str(), nullptr);
    default:
      return text;
  }
}

PgParam ToText(const SqlValue& value) {
  if (const auto* v = std::get_if<int64_t>(&value)) return std::to_string(*v);
  if (const auto* v = std::get_if<double>(&value)) return absl::StrFormat("%.17g", *v);
  if (const auto* v = std::get_if<std::string>(&value)) return *v;
  return std::nullopt;
}

}  // namespace

std::string PostgresPlaceholders(const std::string& sql) {
  std::string out;
  out.reserve(sql.size());
  char quote = 0;
  for (size_t i = 0; i < sql.size(); ++i) {
    const char c = sql[i];
    if (quote != 0) {
      if (c == quote) quote = 0;
    } else if (c == '\'' || c == '"') {
      quote = c;
    } else if (c == '?' && i + 1 < sql.size() && sql[i + 1] >= '0' && sql[i + 1] <= '9') {
      out.push_back('$');
      continue;
    }
    out.push_back(c);
  }
  return out;
}

absl::StatusOr<std::unique_ptr<PostgresDb>> PostgresDb::Open(const std::string& uri) {
  DON_ASSIGN_OR_RETURN(std::unique_ptr<PgConnection> connection,
                       PgConnection::Open(uri, "registry"));
  return std::unique_ptr<PostgresDb>(new PostgresDb(std::move(connection)));
}

PostgresDb::PostgresDb(std::unique_ptr<PgConnection> connection)
    : connection_(std::move(connection)) {}

PostgresDb::~PostgresDb() = default;

absl::StatusOr<std::vector<SqlRow>> PostgresDb::Query(const std::string& sql,
                                                      const std::vector<SqlValue>& params) {
  std::lock_guard<std::recursive_mutex> lock(mutex_);
  std::vector<PgParam> text;
  text.reserve(params.size());
  for (const SqlValue& value : params) text.push_back(ToText(value));
  DON_ASSIGN_OR_RETURN(PgResult result, connection_->Query(PostgresPlaceholders(sql), text));
  changes_ = result.changed;
  std::vector<SqlRow> rows;
  rows.reserve(result.rows.size());
  for (const PgRow& row : result.rows) {
    SqlRow values;
    for (size_t c = 0; c < row.size(); ++c) {
      values.push_back(FromText(row[c], result.column_types[c]));
    }
    rows.push_back(std::move(values));
  }
  return rows;
}

absl::Status PostgresDb::Exec(const std::string& sql) { return Query(sql).status(); }

int64_t PostgresDb::Changes() {
  std::lock_guard<std::recursive_mutex> lock(mutex_);
  return changes_;
}

}  // namespace don::server
