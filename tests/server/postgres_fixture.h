#pragma once
// A GoogleTest fixture for tests against a real PostgreSQL server: one server per test suite
// (tests/server/postgres_process.h), a fresh database per test named after the test, and the
// test skipped with the reason when no server can start.

#include <algorithm>
#include <cctype>
#include <string>

#include "gtest/gtest.h"
#include "server/log.h"
#include "tests/server/postgres_process.h"

namespace don::server::testing {

class PostgresTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { postgres_ = new PostgresProcess(); }
  static void TearDownTestSuite() {
    delete postgres_;
    postgres_ = nullptr;
  }

  /// `prefix` keeps the databases of two suites with a test of the same name apart.
  void SetUpDatabase(const std::string& prefix) {
    SetLoggingEnabled(false);
    if (!postgres_->ok()) GTEST_SKIP() << "no PostgreSQL server: " << postgres_->error();
    std::string name = ::testing::UnitTest::GetInstance()->current_test_info()->name();
    std::transform(name.begin(), name.end(), name.begin(), ::tolower);
    database_ = prefix + name;
    ASSERT_TRUE(postgres_->CreateDatabase(database_)) << database_;
  }

  std::string Uri() const { return postgres_->Uri(database_); }

  inline static PostgresProcess* postgres_ = nullptr;
  std::string database_;
};

}  // namespace don::server::testing
