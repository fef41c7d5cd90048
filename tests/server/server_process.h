#pragma once
// don_server run as a child process on 127.0.0.1 with a free port (--port_file), the simulated
// robot at quarter resolution and `extra_flags` appended, stderr going to `log_path`. For tests
// that need the real executable: its flags, a restart on the same data directory, its exit.

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "grpcpp/grpcpp.h"

namespace don::server::testing {

class ServerProcess {
 public:
  /// `port_file`: where the server writes its port; empty: next to data_dir (give servers that
  /// share a data directory their own).
  ServerProcess(const std::filesystem::path& data_dir, const std::filesystem::path& log_path,
                const std::vector<std::string>& extra_flags = {},
                const std::string& port_file = "") {
    port_file_ = port_file.empty() ? data_dir.string() + ".port" : port_file;
    std::filesystem::remove(port_file_);
    std::vector<std::string> args = {DON_SERVER_PATH,         "--data_dir=" + data_dir.string(),
                                     "--address=127.0.0.1:0", "--camera_scale=0.25",
                                     "--shutdown_grace_s=0",  "--port_file=" + port_file_};
    args.insert(args.end(), extra_flags.begin(), extra_flags.end());
    pid_ = fork();
    if (pid_ == 0) {
      const int fd = open(log_path.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
      dup2(fd, STDERR_FILENO);
      std::vector<char*> argv;
      for (std::string& arg : args) argv.push_back(arg.data());
      argv.push_back(nullptr);
      execv(DON_SERVER_PATH, argv.data());
      _exit(127);
    }
    // Normally about a second (loading LibTorch); generous for a loaded 2-core machine. Stops
    // early if the server exits (its exit status is then exit_status()).
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(180);
    while (port_ == 0 && std::chrono::steady_clock::now() < deadline) {
      std::ifstream in(port_file_);
      if (!(in >> port_)) port_ = 0;
      if (port_ != 0) break;
      int status = 0;
      if (waitpid(pid_, &status, WNOHANG) == pid_) {
        exit_status_ = WIFEXITED(status) ? WEXITSTATUS(status) : -WTERMSIG(status);
        pid_ = -1;
        break;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
  }
  ~ServerProcess() {
    if (pid_ > 0) Signal(SIGKILL);
    std::filesystem::remove(port_file_);
  }
  ServerProcess(const ServerProcess&) = delete;
  ServerProcess& operator=(const ServerProcess&) = delete;

  /// The server's process id; -1 once it has exited.
  pid_t pid() const { return pid_; }
  /// The bound port; 0 if the server did not start.
  int port() const { return port_; }
  /// The exit status of a server that exited before listening, or -1.
  int exit_status() const { return exit_status_; }
  std::string address() const { return "127.0.0.1:" + std::to_string(port_); }
  std::shared_ptr<grpc::Channel> Channel() const {
    return grpc::CreateChannel(address(), grpc::InsecureChannelCredentials());
  }
  /// Sends `signal` and returns the exit status (or -signal).
  int Signal(int signal) {
    kill(pid_, signal);
    int status = 0;
    waitpid(pid_, &status, 0);
    pid_ = -1;
    return WIFEXITED(status) ? WEXITSTATUS(status) : -WTERMSIG(status);
  }

 private:
  pid_t pid_ = -1;
  int port_ = 0;
  int exit_status_ = -1;
  std::string port_file_;
};

}  // namespace don::server::testing
