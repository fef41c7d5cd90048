#include "server/listen_address.h"

#include "gtest/gtest.h"

namespace don::server {
namespace {

TEST(ListenAddressTest, ParsesHostAndPortAndTellsLoopback) {
  auto parsed = ParseListenAddress("127.0.0.1:50051", "--address");
  ASSERT_TRUE(parsed.ok()) << parsed.status();
  EXPECT_EQ(parsed->host, "127.0.0.1");
  EXPECT_EQ(parsed->port, 50051);
  EXPECT_TRUE(parsed->loopback);
  EXPECT_TRUE(ParseListenAddress("127.1.2.3:0", "--address")->loopback);
  EXPECT_TRUE(ParseListenAddress("localhost:1", "--address")->loopback);
  EXPECT_TRUE(ParseListenAddress("[::1]:65535", "--address")->loopback);
  EXPECT_EQ(ParseListenAddress("[::1]:65535", "--address")->host, "::1");
  EXPECT_FALSE(ParseListenAddress("0.0.0.0:50051", "--address")->loopback);
  EXPECT_FALSE(ParseListenAddress("[::]:50051", "--address")->loopback);
  EXPECT_FALSE(ParseListenAddress(":50051", "--address")->loopback);
  EXPECT_FALSE(ParseListenAddress("10.0.0.7:50051", "--address")->loopback);
  EXPECT_FALSE(ParseListenAddress("robot-pc:50051", "--address")->loopback);
}

TEST(ListenAddressTest, RejectsPortsOutOfRangeOrNotPlainDigitsNamingTheFlag) {
  for (const char* bad : {"127.0.0.1:99999", "127.0.0.1:65536", "127.0.0.1:+1", "127.0.0.1: 1",
                          "127.0.0.1:-1", "127.0.0.1:", "127.0.0.1", "127.0.0.1:1e3",
                          "127.0.0.1:0x10", "127.0.0.1:123456", "::1:80", "[::1:80",
                          "[nothost]:80", "bad host:80"}) {
    const auto parsed = ParseListenAddress(bad, "--address");
    EXPECT_EQ(parsed.status().code(), absl::StatusCode::kInvalidArgument) << bad;
    EXPECT_NE(parsed.status().message().find(std::string("--address=") + bad), std::string::npos)
        << parsed.status();
  }
  EXPECT_NE(ParseListenAddress("127.0.0.1:99999", "--address").status().message().find("99999"),
            std::string::npos);
}

}  // namespace
}  // namespace don::server
