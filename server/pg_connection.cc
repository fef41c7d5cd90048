#include "server/pg_connection.h"

#include <libpq-fe.h>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"

namespace don::server {

std::string UriWithoutPassword(const std::string& uri) {
  const size_t scheme = uri.find("://");
  const size_t at = uri.find('@');
  if (scheme == std::string::npos || at == std::string::npos || at < scheme) return uri;
  const size_t colon = uri.find(':', scheme + 3);
  if (colon == std::string::npos || colon > at) return uri;
  return absl::StrCat(uri.substr(0, colon + 1), "***", uri.substr(at));
}

absl::StatusOr<std::unique_ptr<PgConnection>> PgConnection::Open(const std::string& uri,
                                                                 const std::string& what) {
  PGconn* conn = PQconnectdb(uri.c_str());
  if (conn == nullptr || PQstatus(conn) != CONNECTION_OK) {
    const std::string message = conn != nullptr ? PQerrorMessage(conn) : "out of memory";
    if (conn != nullptr) PQfinish(conn);
    return absl::UnavailableError(
        absl::StrCat("cannot connect to ", what, " ", UriWithoutPassword(uri), ": ", message));
  }
  // NOTICEs ("relation jobs already exists, skipping") would go to stderr, between the logfmt
  // lines.
  PQsetNoticeProcessor(conn, [](void*, const char*) {}, nullptr);
  return std::unique_ptr<PgConnection>(new PgConnection(conn, uri, what));
}

PgConnection::~PgConnection() { PQfinish(conn_); }

absl::StatusOr<PgResult> PgConnection::Query(const std::string& sql,
                                             const std::vector<PgParam>& params) {
  std::lock_guard<std::mutex> lock(mutex_);
  for (int attempt = 0;; ++attempt) {
    absl::StatusOr<PgResult> result = QueryOnce(sql, params);
    if (result.ok() || PQstatus(conn_) == CONNECTION_OK || attempt == 1) return result;
    PQreset(conn_);  // the server restarted or the connection dropped: once more
  }
}

absl::StatusOr<PgResult> PgConnection::QueryOnce(const std::string& sql,
                                                 const std::vector<PgParam>& params) {
  std::vector<const char*> values;
  for (const PgParam& param : params) values.push_back(param ? param->c_str() : nullptr);
  // Without parameters, PQexec: it runs several statements in one string (a schema).
  PGresult* result =
      params.empty() ? PQexec(conn_, sql.c_str())
                     : PQexecParams(conn_, sql.c_str(), static_cast<int>(values.size()), nullptr,
                                    values.data(), nullptr, nullptr, 0);
  const ExecStatusType status = result != nullptr ? PQresultStatus(result) : PGRES_FATAL_ERROR;
  if (status != PGRES_COMMAND_OK && status != PGRES_TUPLES_OK) {
    const char* sqlstate = result ? PQresultErrorField(result, PG_DIAG_SQLSTATE) : nullptr;
    const char* constraint = result ? PQresultErrorField(result, PG_DIAG_CONSTRAINT_NAME) : nullptr;
    const std::string message = PQerrorMessage(conn_);
    const bool duplicate = sqlstate != nullptr && std::string(sqlstate) == "23505";
    const std::string constraint_name = constraint ? constraint : "?";
    PQclear(result);
    if (duplicate) {
      return absl::AlreadyExistsError(
          absl::StrCat(what_, ": duplicate key (", constraint_name, ")"));
    }
    if (PQstatus(conn_) != CONNECTION_OK) {
      return absl::UnavailableError(
          absl::StrCat(what_, " ", UriWithoutPassword(uri_), " unreachable: ", message));
    }
    return absl::InternalError(absl::StrCat(what_, " query failed: ", message));
  }
  PgResult out;
  const int rows = PQntuples(result), columns = PQnfields(result);
  for (int c = 0; c < columns; ++c) out.column_types.push_back(PQftype(result, c));
  for (int r = 0; r < rows; ++r) {
    PgRow row;
    for (int c = 0; c < columns; ++c) {
      row.push_back(PQgetisnull(result, r, c) ? std::string() : PQgetvalue(result, r, c));
    }
    out.rows.push_back(std::move(row));
  }
  if (!absl::SimpleAtoi(PQcmdTuples(result), &out.changed)) out.changed = 0;
  PQclear(result);
  return out;
}

}  // namespace don::server
