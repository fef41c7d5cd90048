#include "client/context.h"

#include <chrono>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "client/output.h"

namespace don::client {

Context::Context(GlobalOptions options, std::ostream& out, std::ostream& err,
                 bool err_is_terminal)
    : options_(std::move(options)), out_(out), err_(err), err_is_terminal_(err_is_terminal) {}

std::shared_ptr<grpc::Channel> Context::channel() {
  if (channel_ == nullptr) {
    grpc::ChannelArguments arguments;
    // Descriptor images exceed gRPC's 4 MiB default (see proto/don/v1/common.proto).
    arguments.SetMaxReceiveMessageSize(options_.max_message_mb << 20);
    arguments.SetMaxSendMessageSize(options_.max_message_mb << 20);
    std::shared_ptr<grpc::ChannelCredentials> credentials = grpc::InsecureChannelCredentials();
    if (!options_.tls_ca_pem.empty()) {
      grpc::SslCredentialsOptions ssl;
      ssl.pem_root_certs = options_.tls_ca_pem;
      credentials = grpc::SslCredentials(ssl);
    }
    channel_ = grpc::CreateCustomChannel(options_.server, credentials, arguments);
  }
  return channel_;
}

std::unique_ptr<grpc::ClientContext> Context::NewCall(bool with_deadline) const {
  auto call = std::make_unique<grpc::ClientContext>();
  if (with_deadline) {
    call->set_deadline(std::chrono::system_clock::now() +
                       std::chrono::milliseconds(static_cast<int64_t>(options_.timeout_s * 1000)));
  }
  if (!options_.token.empty()) call->AddMetadata("authorization", "Bearer " + options_.token);
  return call;
}

void Context::SetCommand(std::string name, std::map<std::string, std::string> field_flags) {
  command_ = std::move(name);
  field_flags_ = std::move(field_flags);
}

std::string Context::HintFor(const grpc::Status& status) const {
  const std::string& message = status.error_message();
  switch (status.error_code()) {
    case grpc::StatusCode::UNAVAILABLE:
      return absl::StrCat("is don_server running at ", options_.server,
                          "? Start it with `don_server --data_dir=DIR` or pass --server=HOST:PORT");
    case grpc::StatusCode::DEADLINE_EXCEEDED:
      return absl::StrCat("no answer within ", options_.timeout_s,
                          " s; raise --timeout-s for slow calls (first use of a model loads it)");
    case grpc::StatusCode::UNAUTHENTICATED:
      return options_.token.empty()
                 ? "this call needs the server's token: pass --token-file=PATH (or --token, or "
                   "set DON_TOKEN)"
                 : "the token was refused: use the one in the server's --token_file";
    case grpc::StatusCode::UNIMPLEMENTED:
      return absl::StrCat("the server at ", options_.server,
                          " does not implement this call; update don_server");
    case grpc::StatusCode::RESOURCE_EXHAUSTED:
      return "send a smaller image, or raise --max-message-mb here and the server's "
             "--max_message_mb";
    case grpc::StatusCode::ABORTED:
      return "the robot is busy; wait for the job holding it (`donctl jobs list "
             "--state=running`) or retry";
    case grpc::StatusCode::NOT_FOUND: {
      for (const char* collection : {"scenes", "models", "jobs", "references"}) {
        if (absl::StrContains(message, absl::StrCat(collection, "/"))) {
          const std::string list = std::string(collection) == "references"
                                       ? "donctl grasp references"
                                       : absl::StrCat("donctl ", collection, " list");
          return absl::StrCat("see what exists with `", list, "`");
        }
      }
      return "";
    }
    case grpc::StatusCode::FAILED_PRECONDITION:
      if (absl::StrContains(message, "e-stop")) return "clear the e-stop with `donctl robot reset`";
      if (absl::StrContains(message, "not ready")) {
        return "wait for its training job (`donctl jobs watch jobs/ID`)";
      }
      if (absl::StrContains(message, "mask")) return "process the scene first (masks are missing)";
      return "";
    case grpc::StatusCode::INVALID_ARGUMENT: {
      // The server names the request field first ("overrides: steps ..."); say which flag sets it.
      // The longest field named wins ("objects_per_scene" over "objects").
      std::string best_field, best_flag;
      for (const auto& [field, flag] : field_flags_) {
        const bool named =
            absl::StartsWith(message, field) || absl::StrContains(message, " " + field + " ") ||
            absl::StrContains(message, field + ":") || absl::StrContains(message, field + " is");
        if (named && field.size() > best_field.size()) {
          best_field = field;
          best_flag = flag;
        }
      }
      if (!best_flag.empty()) return absl::StrCat("check ", best_flag, " (see `", command_, " --help`)");
      return absl::StrCat("see `", command_, " --help`");
    }
    default:
      return "";
  }
}

int Context::Fail(const grpc::Status& status) {
  const ExitCode code = ExitCodeFor(status.error_code());
  const std::string hint = HintFor(status);
  const std::string message =
      absl::StrCat(StatusCodeName(status.error_code()), ": ", status.error_message());
  return Report(code, StatusCodeName(status.error_code()), status.error_message(), message, hint);
}

int Context::Fail(const absl::Status& status) {
  // absl::StatusCode and grpc::StatusCode share their numbering (google.rpc.Code).
  return Fail(grpc::Status(static_cast<grpc::StatusCode>(status.code()),
                           std::string(status.message())));
}

int Context::Fail(ExitCode code, const std::string& message, const std::string& hint) {
  return Report(code,
                code == kExitUsage ? "USAGE" : code == kExitNotFound ? "NOT_FOUND" : "ERROR",
                message, message, hint);
}

int Context::Report(int code, const std::string& code_name, const std::string& message,
                    const std::string& human_message, const std::string& hint) {
  if (options_.json) {
    google::protobuf::Struct error;
    (*error.mutable_fields())["code"] = StringValue(code_name);
    (*error.mutable_fields())["message"] = StringValue(message);
    (*error.mutable_fields())["hint"] = StringValue(hint);
    (*error.mutable_fields())["exit_code"] = NumberValue(code);
    google::protobuf::Struct wrapper;
    *(*wrapper.mutable_fields())["error"].mutable_struct_value() = error;
    err_ << ToJson(wrapper) << "\n";
  } else {
    err_ << command_ << ": " << human_message << "\n";
    if (!hint.empty()) err_ << "  hint: " << hint << "\n";
  }
  return code;
}

void Context::Emit(const google::protobuf::Value& value, const std::function<void()>& human) {
  if (options_.json) {
    out_ << ToJson(value) << "\n";
  } else {
    human();
  }
}

std::string ResourceName(const std::string& collection, const std::string& name_or_id) {
  const std::string prefix = collection + "/";
  return absl::StartsWith(name_or_id, prefix) ? name_or_id : prefix + name_or_id;
}

}  // namespace don::client
