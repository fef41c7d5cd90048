#pragma once
// A real PostgreSQL server for tests and benchmarks: initdb into a fresh temp directory, then
// pg_ctl start on a free loopback port (Unix socket in that directory too), stopped and removed
// by the destructor. PostgreSQL refuses to run as root, so as root the binaries run as the
// `postgres` user (which the Debian postgresql package creates) with the directory chowned to it.
//
// Binaries: $DON_POSTGRES_BIN, else /usr/lib/postgresql/15/bin (Debian 12's postgresql-15).
// ok() is false, with error() saying why, when they are missing or the server fails to start;
// callers skip then (GTEST_SKIP) rather than fail.

#include <arpa/inet.h>
#include <grp.h>
#include <netinet/in.h>
#include <pwd.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>
#include <string>
#include <vector>

namespace don::server::testing {

class PostgresProcess {
 public:
  PostgresProcess() {
    const char* bin = std::getenv("DON_POSTGRES_BIN");
    bin_ = bin != nullptr && *bin ? bin : "/usr/lib/postgresql/15/bin";
    if (!std::filesystem::exists(bin_ / "initdb") || !std::filesystem::exists(bin_ / "pg_ctl")) {
      error_ = "PostgreSQL server binaries not found in " + bin_.string() +
               " (install the postgresql package, or set DON_POSTGRES_BIN)";
      return;
    }
    if (getuid() == 0) {
      const passwd* user = getpwnam("postgres");
      if (user == nullptr) {
        error_ = "running as root and there is no `postgres` user to run PostgreSQL as";
        return;
      }
      uid_ = user->pw_uid;
      gid_ = user->pw_gid;
    }
    std::random_device random;
    dir_ = std::filesystem::temp_directory_path() /
           ("don_pg_" + std::to_string(getpid()) + "_" + std::to_string(random() % 1000000));
    std::filesystem::remove_all(dir_);
    std::filesystem::create_directories(dir_);
    if (uid_ >= 0 && chown(dir_.c_str(), uid_, gid_) != 0) {
      error_ = "cannot chown " + dir_.string() + " to postgres";
      return;
    }
    port_ = FreePort();
    const std::string data = (dir_ / "data").string();
    if (Run({(bin_ / "initdb").string(), "-D", data, "-U", "postgres", "-A", "trust", "-E",
             "UTF8", "--no-sync"}) != 0) {
      error_ = "initdb failed (see " + (dir_ / "command.log").string() + ")";
      return;
    }
    const std::string server_options =
        "-p " + std::to_string(port_) + " -k " + dir_.string() +
        " -c listen_addresses=127.0.0.1 -c fsync=off -c synchronous_commit=off"
        " -c full_page_writes=off -c max_connections=100";
    if (Run({(bin_ / "pg_ctl").string(), "-D", data, "-l", (dir_ / "server.log").string(), "-w",
             "-t", "120", "-o", server_options, "start"}) != 0) {
      error_ = "pg_ctl start failed (see " + (dir_ / "server.log").string() + ")";
      return;
    }
    started_ = true;
  }

  ~PostgresProcess() {
    if (started_) {
      Run({(bin_ / "pg_ctl").string(), "-D", (dir_ / "data").string(), "-m", "immediate", "-w",
           "stop"});
    }
    if (!dir_.empty() && std::getenv("DON_KEEP_POSTGRES") == nullptr) {
      std::error_code error;
      std::filesystem::remove_all(dir_, error);
    }
  }
  PostgresProcess(const PostgresProcess&) = delete;
  PostgresProcess& operator=(const PostgresProcess&) = delete;

  bool ok() const { return started_; }
  const std::string& error() const { return error_; }
  int port() const { return port_; }
  const std::filesystem::path& dir() const { return dir_; }

  /// A libpq URI of `database` as the superuser `postgres` over loopback TCP.
  std::string Uri(const std::string& database = "postgres") const {
    return "postgresql://postgres@127.0.0.1:" + std::to_string(port_) + "/" + database;
  }

  /// Creates an empty database (createdb); false if that fails.
  bool CreateDatabase(const std::string& name) {
    return Run({(bin_ / "createdb").string(), "-h", "127.0.0.1", "-p", std::to_string(port_), "-U",
                "postgres", name}) == 0;
  }

 private:
  static int FreePort() {
    const int fd = socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in address{};
    address.sin_family = AF_INET;
    address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    address.sin_port = 0;
    socklen_t length = sizeof(address);
    int port = 0;
    if (bind(fd, reinterpret_cast<sockaddr*>(&address), sizeof(address)) == 0 &&
        getsockname(fd, reinterpret_cast<sockaddr*>(&address), &length) == 0) {
      port = ntohs(address.sin_port);
    }
    close(fd);
    return port != 0 ? port : 45432;
  }

  // Runs a command (as `postgres` when this process is root); output appended to command.log.
  int Run(std::vector<std::string> args) {
    const std::string log = (dir_ / "command.log").string();
    const pid_t pid = fork();
    if (pid == 0) {
      if (uid_ >= 0) {
        if (setgroups(0, nullptr) != 0 || setgid(gid_) != 0 || setuid(uid_) != 0) _exit(126);
      }
      FILE* out = std::fopen(log.c_str(), "a");
      if (out != nullptr) {
        dup2(fileno(out), STDOUT_FILENO);
        dup2(fileno(out), STDERR_FILENO);
      }
      if (chdir(dir_.c_str()) != 0) _exit(126);
      std::vector<char*> argv;
      for (std::string& arg : args) argv.push_back(arg.data());
      argv.push_back(nullptr);
      execv(argv[0], argv.data());
      _exit(127);
    }
    int status = 0;
    if (pid < 0 || waitpid(pid, &status, 0) != pid) return -1;
    return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  }

  std::filesystem::path bin_;
  std::filesystem::path dir_;
  int uid_ = -1, gid_ = -1;
  int port_ = 0;
  bool started_ = false;
  std::string error_;
};

}  // namespace don::server::testing
