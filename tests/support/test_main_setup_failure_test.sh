#!/usr/bin/env bash
# ctest `test_main_setup_failure`: with the tests' main (tests/support/gtest_main.cc), a test whose
# suite's SetUpTestSuite failed exits non-zero and prints no "[  SKIPPED ]" (ctest's rule for
# gtest_discover_tests would count it as skipped), while a test that skips on purpose still does.
#   test_main_setup_failure_test.sh PROBE
set -uo pipefail
PROBE="$1"
fail() { echo "FAIL: $*"; echo "--- output:"; echo "$out"; exit 1; }

out=$(DON_PROBE_FAIL_SETUP=1 "$PROBE" --gtest_filter=ProbeSuite.RunsWhenItsSetUpPasses 2>&1)
code=$?
[ "$code" -ne 0 ] || fail "a failed suite set-up exited 0"
grep -qF '[  SKIPPED ]' <<<"$out" && fail "a failed suite set-up printed [  SKIPPED ]"
grep -qF '[  FAILED  ] ProbeSuite.RunsWhenItsSetUpPasses' <<<"$out" ||
  fail "the test of a failed suite set-up is not reported failed"
grep -qF "the probe's set-up fails on purpose" <<<"$out" || fail "the set-up's own message is missing"

out=$("$PROBE" --gtest_filter=ProbeSuite.RunsWhenItsSetUpPasses 2>&1)
code=$?
[ "$code" -eq 0 ] || fail "the probe's test failed with a working set-up (exit $code)"
grep -qF '[       OK ] ProbeSuite.RunsWhenItsSetUpPasses' <<<"$out" || fail "the test did not pass"

out=$("$PROBE" --gtest_filter=ProbeSkip.SkipsOnPurpose 2>&1)
code=$?
[ "$code" -eq 0 ] || fail "a deliberate skip exited $code"
grep -qF '[  SKIPPED ] ProbeSkip.SkipsOnPurpose' <<<"$out" || fail "a deliberate skip no longer prints [  SKIPPED ]"
grep -qF 'skipped on purpose' <<<"$out" || fail "a deliberate skip's reason is missing"
echo "test_main_setup_failure: ok"
