#pragma once
// What every donctl command gets: the global options, the channel to the server, the output
// streams, and the one place where a failed call becomes a message and an exit code.

#include <functional>
#include <map>
#include <memory>
#include <ostream>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "client/command_line.h"
#include "client/exit_codes.h"
#include "google/protobuf/struct.pb.h"
#include "grpcpp/grpcpp.h"

namespace don::client {

struct GlobalOptions {
  std::string server = "127.0.0.1:50051";  ///< don_server's default --address
  bool json = false;
  double timeout_s = 60;  ///< deadline of unary calls (streams have none)
  int max_message_mb = 64;  ///< receive limit; the server's default --max_message_mb
  /// Sent as `authorization: Bearer <token>` on every call when set (--token, --token-file or
  /// $DON_TOKEN); the server requires it on mutating and robot calls when it has a token.
  std::string token;
  /// PEM root certificate(s) that sign the server's TLS certificate (--tls-ca); empty:
  /// plaintext.
  std::string tls_ca_pem;
};

/// Thread-compatible: one per donctl invocation.
class Context {
 public:
  Context(GlobalOptions options, std::ostream& out, std::ostream& err, bool err_is_terminal);

  const GlobalOptions& options() const { return options_; }
  bool json() const { return options_.json; }
  std::ostream& out() { return out_; }
  std::ostream& err() { return err_; }
  bool err_is_terminal() const { return err_is_terminal_; }
  /// Created on first use.
  std::shared_ptr<grpc::Channel> channel();
  /// A call context with the unary deadline (or none, for streams) and the token.
  std::unique_ptr<grpc::ClientContext> NewCall(bool with_deadline = true) const;

  /// The command's name ("scenes get") and its proto-field -> flag table, for error messages.
  void SetCommand(std::string name, std::map<std::string, std::string> field_flags);

  /// Reports a failed call: "donctl scenes get: NOT_FOUND: <server message>" plus a hint of what
  /// to do, on stderr (a JSON object with --json). Returns the exit code for the status.
  int Fail(const grpc::Status& status);
  /// A local failure (a file that cannot be read, ...) reported like a call's.
  int Fail(const absl::Status& status);
  /// Reports a usage error (exit 2) or another local failure with an explicit exit code.
  int Fail(ExitCode code, const std::string& message, const std::string& hint = "");

  /// With --json prints `value`; otherwise calls `human`.
  void Emit(const google::protobuf::Value& value, const std::function<void()>& human);

 private:
  // Writes an error (JSON on stderr with --json, else "command: human_message" and the hint)
  // and returns `code`.
  int Report(int code, const std::string& code_name, const std::string& message,
             const std::string& human_message, const std::string& hint);
  std::string HintFor(const grpc::Status& status) const;

  GlobalOptions options_;
  std::ostream& out_;
  std::ostream& err_;
  bool err_is_terminal_;
  std::shared_ptr<grpc::Channel> channel_;
  std::string command_ = "donctl";
  std::map<std::string, std::string> field_flags_;
};

/// One subcommand: `donctl GROUP VERB ARGS [flags]` (VERB empty for `donctl train`).
struct Command {
  std::string group;
  std::string verb;
  std::string arguments;  ///< positional arguments for help, e.g. "NAME"
  size_t min_positionals = 0;
  size_t max_positionals = 0;
  std::string summary;
  std::vector<FlagSpec> flags;
  /// Request field names the server may name in INVALID_ARGUMENT -> the flag that sets them.
  std::map<std::string, std::string> field_flags;
  std::function<int(Context&, const ParsedArgs&)> run;
};

std::vector<Command> SceneCommands();
std::vector<Command> JobCommands();      // jobs ..., train
std::vector<Command> ModelCommands();
std::vector<Command> DescriptorCommands();  // descriptors compute, match
std::vector<Command> RobotCommands();
std::vector<Command> GraspCommands();

/// --page-size, --page-token and --all, for list commands.
std::vector<FlagSpec> PageFlags();

/// "jobs/abc" for ("jobs", "abc") and ("jobs", "jobs/abc").
std::string ResourceName(const std::string& collection, const std::string& name_or_id);

/// The whole command line (no program name): parses, runs and returns the exit code.
int RunDonctl(const std::vector<std::string>& args, std::ostream& out, std::ostream& err,
              bool err_is_terminal);

}  // namespace don::client
