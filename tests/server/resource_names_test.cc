#include "server/resource_names.h"

#include "gtest/gtest.h"
#include "server/descriptor_service.h"

namespace don::server {
namespace {

TEST(ParseDecimalTest, TakesDigitsOnly) {
  EXPECT_EQ(ParseDecimal("0", 5), 0);
  EXPECT_EQ(ParseDecimal("65535", 5), 65535);
  EXPECT_EQ(ParseDecimal("007", 5), 7);
  EXPECT_EQ(ParseDecimal("123456789", 9), 123456789);
  for (const char* bad : {"", "+1", " 1", "1 ", "-1", "-0", "0x10", "1e3", "1.0", "١"}) {
    EXPECT_FALSE(ParseDecimal(bad, 9).has_value()) << bad;
  }
  EXPECT_FALSE(ParseDecimal("123456", 5).has_value());  // more digits than allowed
}

TEST(ParseFrameNameTest, AcceptsTheNamesTheServerWritesOnly) {
  const auto parsed = ParseFrameName("scenes/abc/frames/13", "image.frame");
  ASSERT_TRUE(parsed.ok()) << parsed.status();
  EXPECT_EQ(parsed->first, "abc");
  EXPECT_EQ(parsed->second, 13);
  EXPECT_EQ(ParseFrameName("scenes/abc/frames/0", "f")->second, 0);
  for (const char* bad :
       {"scenes/abc/frames/ 1", "scenes/abc/frames/+1", "scenes/abc/frames/1 ",
        "scenes/abc/frames/01", "scenes/abc/frames/-1", "scenes/abc/frames/", "scenes/abc/frames/x",
        "scenes/abc/frames/1/", "scenes/abc/frames/9999999999", "frames/+1", "scenes/abc",
        "jobs/abc/frames/1", "scenes/../frames/1"}) {
    const auto status = ParseFrameName(bad, "image.frame").status();
    EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument) << bad;
    EXPECT_NE(status.message().find("image.frame"), std::string::npos) << status;
  }
}

}  // namespace
}  // namespace don::server
