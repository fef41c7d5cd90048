// The test executables' main: GoogleTest's own, except that a test not run because its suite's
// SetUpTestSuite failed reads as failed, not skipped.
//
// Why: when SetUpTestSuite has a fatal failure, GoogleTest (1.12) skips every test of the suite
// and prints "[  SKIPPED ]" for each; the executable exits 1, but ctest's rule for
// gtest_discover_tests ("[  SKIPPED ]" in the output means skipped) wins over the exit status,
// so a broken suite set-up (a training that timed out under load, a server that did not start)
// was counted as skipped and the run passed. This main wraps the default printer: for such a
// test it prints "[  FAILED  ]" lines instead, and the summary names the suites whose set-up
// failed. Tests that skip on purpose (GTEST_SKIP() << "reason": missing data or packages) print
// as before. Checked by the ctest `test_main_setup_failure` (tests/support/CMakeLists.txt).

#include <cstdio>
#include <memory>
#include <set>
#include <string>

#include "gtest/gtest.h"

namespace {

class SuiteSetUpFailurePrinter : public testing::TestEventListener {
 public:
  explicit SuiteSetUpFailurePrinter(testing::TestEventListener* inner) : inner_(inner) {}

  void OnTestProgramStart(const testing::UnitTest& unit_test) override {
    inner_->OnTestProgramStart(unit_test);
  }
  void OnTestIterationStart(const testing::UnitTest& unit_test, int iteration) override {
    inner_->OnTestIterationStart(unit_test, iteration);
  }
  void OnEnvironmentsSetUpStart(const testing::UnitTest& unit_test) override {
    inner_->OnEnvironmentsSetUpStart(unit_test);
  }
  void OnEnvironmentsSetUpEnd(const testing::UnitTest& unit_test) override {
    inner_->OnEnvironmentsSetUpEnd(unit_test);
  }
  void OnTestSuiteStart(const testing::TestSuite& suite) override {
    suite_ = &suite;
    inner_->OnTestSuiteStart(suite);
  }
  void OnTestStart(const testing::TestInfo& info) override { inner_->OnTestStart(info); }
  void OnTestPartResult(const testing::TestPartResult& result) override {
    if (result.skipped() && CurrentSuiteSetUpFailed()) {
      std::printf("%s:%d: Failure\nnot run: the set-up of its suite failed (above)\n",
                  result.file_name() ? result.file_name() : "unknown file", result.line_number());
      std::fflush(stdout);
      return;
    }
    inner_->OnTestPartResult(result);
  }
  void OnTestEnd(const testing::TestInfo& info) override {
    if (info.result()->Skipped() && CurrentSuiteSetUpFailed()) {
      failed_suites_.insert(info.test_suite_name());
      ++not_run_;
      std::printf("[  FAILED  ] %s.%s (its suite's set-up failed)\n", info.test_suite_name(),
                  info.name());
      std::fflush(stdout);
      return;
    }
    inner_->OnTestEnd(info);
  }
  void OnTestSuiteEnd(const testing::TestSuite& suite) override {
    inner_->OnTestSuiteEnd(suite);
    suite_ = nullptr;
  }
  void OnEnvironmentsTearDownStart(const testing::UnitTest& unit_test) override {
    inner_->OnEnvironmentsTearDownStart(unit_test);
  }
  void OnEnvironmentsTearDownEnd(const testing::UnitTest& unit_test) override {
    inner_->OnEnvironmentsTearDownEnd(unit_test);
  }
  void OnTestIterationEnd(const testing::UnitTest& unit_test, int iteration) override {
    if (failed_suites_.empty()) {
      inner_->OnTestIterationEnd(unit_test, iteration);
      return;
    }
    // The default summary would list these tests under "[  SKIPPED ]"; this one does not.
    std::string suites;
    for (const std::string& name : failed_suites_) suites += (suites.empty() ? "" : ", ") + name;
    std::printf(
        "[==========] %d tests from %d test suites ran.\n"
        "[  PASSED  ] %d tests.\n"
        "[  FAILED  ] %d tests failed and %d were not run because the set-up of their suite "
        "failed (%s).\n",
        unit_test.test_to_run_count(), unit_test.test_suite_to_run_count(),
        unit_test.successful_test_count(), unit_test.failed_test_count(), not_run_, suites.c_str());
    std::fflush(stdout);
  }
  void OnTestProgramEnd(const testing::UnitTest& unit_test) override {
    inner_->OnTestProgramEnd(unit_test);
  }

 private:
  // The suite running now (its set-up runs after OnTestSuiteStart). Not read through
  // UnitTest::current_test_suite(): GoogleTest calls OnTestPartResult holding the lock that
  // takes.
  bool CurrentSuiteSetUpFailed() const {
    return suite_ != nullptr && suite_->ad_hoc_test_result().Failed();
  }

  std::unique_ptr<testing::TestEventListener> inner_;
  const testing::TestSuite* suite_ = nullptr;
  std::set<std::string> failed_suites_;
  int not_run_ = 0;
};

}  // namespace

int main(int argc, char** argv) {
  testing::InitGoogleTest(&argc, argv);
  testing::TestEventListeners& listeners = testing::UnitTest::GetInstance()->listeners();
  // Released, the default printer is ours to wrap (and to delete).
  if (testing::TestEventListener* printer = listeners.Release(listeners.default_result_printer())) {
    listeners.Append(new SuiteSetUpFailurePrinter(printer));
  }
  return RUN_ALL_TESTS();
}
