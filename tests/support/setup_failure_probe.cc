// A probe for tests/support/gtest_main.cc, run by tests/support/test_main_setup_failure_test.sh:
// its suite's set-up fails when DON_PROBE_FAIL_SETUP is set, and one test skips on purpose.
#include <cstdlib>

#include "gtest/gtest.h"

namespace {

class ProbeSuite : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    ASSERT_EQ(std::getenv("DON_PROBE_FAIL_SETUP"), nullptr)
        << "the probe's set-up fails on purpose";
  }
};

TEST_F(ProbeSuite, RunsWhenItsSetUpPasses) { SUCCEED(); }

TEST(ProbeSkip, SkipsOnPurpose) { GTEST_SKIP() << "skipped on purpose"; }

}  // namespace
