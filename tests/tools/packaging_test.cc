// The container image installs exactly the setup script's package list.

#include <fstream>
#include <sstream>
#include <string>

#include "gtest/gtest.h"

namespace {

std::string Read(const std::string& path) {
  std::ifstream in(path);
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

TEST(PackagingTest, DockerfileInstallsTheSetupScriptsPackageList) {
  const std::string dockerfile = Read(std::string(DON_SOURCE_DIR) + "/docker/Dockerfile");
  const std::string setup = Read(std::string(DON_SOURCE_DIR) + "/scripts/setup.sh");
  ASSERT_FALSE(dockerfile.empty());
  ASSERT_FALSE(setup.empty());
  EXPECT_NE(dockerfile.find("COPY scripts/packages.txt"), std::string::npos);
  EXPECT_NE(dockerfile.find("/tmp/packages.txt"), std::string::npos);
  EXPECT_NE(setup.find("scripts/packages.txt"), std::string::npos);
  // And the list names the heavy libraries the build finds.
  const std::string packages = Read(std::string(DON_SOURCE_DIR) + "/scripts/packages.txt");
  for (const char* package : {"libtorch-dev", "libopen3d-dev", "libpcl-dev", "libembree-dev",
                              "libgrpc++-dev", "libceres-dev", "sweethome3d-furniture"}) {
    EXPECT_NE(packages.find(package), std::string::npos) << package;
  }
}

}  // namespace
