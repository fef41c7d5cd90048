#include "server/auth.h"

#include <fstream>
#include <set>
#include <sstream>

#include "absl/strings/ascii.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "grpc/grpc_security.h"

namespace don::server {
namespace {

constexpr absl::string_view kBearerPrefix = "Bearer ";
constexpr size_t kMinTokenLength = 16;

const std::set<std::string, std::less<>>& OpenMethods() {
  static const auto* methods = new std::set<std::string, std::less<>>{
      "/don.v1.SceneService/ListScenes",
      "/don.v1.SceneService/GetScene",
      "/don.v1.SceneService/ListSceneFrames",
      "/don.v1.JobService/GetJob",
      "/don.v1.JobService/ListJobs",
      "/don.v1.JobService/WatchJob",
      "/don.v1.TrainingService/GetTraining",
      "/don.v1.TrainingService/ListTrainings",
      "/don.v1.TrainingService/WatchTraining",
      "/don.v1.TrainingService/ListTrainingPresets",
      "/don.v1.ModelService/ListModels",
      "/don.v1.ModelService/GetModel",
      "/don.v1.GraspingService/GetReference",
      "/don.v1.GraspingService/ListReferences",
      "/don.v1.DescriptorService/ComputeDescriptors",
      "/don.v1.DescriptorService/FindBestMatch",
  };
  return *methods;
}

// Whole services that are open.
constexpr absl::string_view kOpenServicePrefixes[] = {
    "/grpc.health.v1.Health/",
    "/grpc.reflection.v1alpha.ServerReflection/",
    "/grpc.reflection.v1.ServerReflection/",
};

absl::StatusOr<std::string> ReadFile(const std::string& path, absl::string_view what) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::InvalidArgumentError(absl::StrCat(what, " ", path, " cannot be read"));
  std::stringstream text;
  text << in.rdbuf();
  if (in.bad()) return absl::InvalidArgumentError(absl::StrCat(what, " ", path, " cannot be read"));
  return text.str();
}

absl::string_view SliceView(const grpc_slice& slice) {
  return absl::string_view(reinterpret_cast<const char*>(GRPC_SLICE_START_PTR(slice)),
                           GRPC_SLICE_LENGTH(slice));
}

// The C core's auth metadata processor: runs once per call on its initial metadata.
void ProcessAuthMetadata(void* state, grpc_auth_context* /*context*/, const grpc_metadata* md,
                         size_t num_md, grpc_process_auth_metadata_done_cb done,
                         void* user_data) {
  const std::string& token = *static_cast<const std::string*>(state);
  absl::string_view method, authorization;
  bool has_authorization = false;
  for (size_t i = 0; i < num_md; ++i) {
    const absl::string_view key = SliceView(md[i].key);
    if (key == ":path") method = SliceView(md[i].value);
    if (key == "authorization") {
      authorization = SliceView(md[i].value);
      has_authorization = true;
    }
  }
  const absl::Status status = CheckAuthorization(method, has_authorization, authorization, token);
  if (status.ok()) {
    done(user_data, nullptr, 0, nullptr, 0, GRPC_STATUS_OK, nullptr);
  } else {
    const std::string message(status.message());
    done(user_data, nullptr, 0, nullptr, 0, GRPC_STATUS_UNAUTHENTICATED, message.c_str());
  }
}

void DestroyToken(void* state) { delete static_cast<std::string*>(state); }

// Server credentials built from C-core credentials (insecure or TLS) with the token check
// attached. (Overriding the private virtual AddPortToServer is how grpc::Server binds them.)
class CheckedServerCredentials final : public grpc::ServerCredentials {
 public:
  CheckedServerCredentials(SecurityOptions options, std::string cert_pem, std::string key_pem)
      : options_(std::move(options)), cert_pem_(std::move(cert_pem)),
        key_pem_(std::move(key_pem)) {}

  void SetAuthMetadataProcessor(const std::shared_ptr<grpc::AuthMetadataProcessor>&) override {
    // The token check is the processor; another one would replace it.
    GPR_ASSERT(false && "CheckedServerCredentials has its own auth metadata processor");
  }

 private:
  int AddPortToServer(const std::string& address, grpc_server* server) override {
    grpc_server_credentials* credentials = nullptr;
    if (options_.tls_cert_file.empty()) {
      credentials = grpc_insecure_server_credentials_create();
    } else {
      grpc_ssl_pem_key_cert_pair pair{key_pem_.c_str(), cert_pem_.c_str()};
      credentials = grpc_ssl_server_credentials_create_ex(
          nullptr, &pair, 1, GRPC_SSL_DONT_REQUEST_CLIENT_CERTIFICATE, nullptr);
    }
    if (credentials == nullptr) return 0;
    if (!options_.token.empty()) {
      grpc_auth_metadata_processor processor{ProcessAuthMetadata, DestroyToken,
                                             new std::string(options_.token)};
      grpc_server_credentials_set_auth_metadata_processor(credentials, processor);
    }
    const int port = grpc_server_add_http2_port(server, address.c_str(), credentials);
    grpc_server_credentials_release(credentials);
    return port;
  }

  SecurityOptions options_;
  std::string cert_pem_, key_pem_;
};

}  // namespace

bool IsOpenMethod(absl::string_view method) {
  for (absl::string_view prefix : kOpenServicePrefixes) {
    if (absl::StartsWith(method, prefix)) return true;
  }
  return OpenMethods().count(method) > 0;
}

bool ConstantTimeEquals(absl::string_view a, absl::string_view b) {
  // Every byte of the longer string is visited; the result is accumulated without branches.
  const size_t length = a.size() > b.size() ? a.size() : b.size();
  volatile unsigned char difference = a.size() == b.size() ? 0 : 1;
  for (size_t i = 0; i < length; ++i) {
    const unsigned char x = i < a.size() ? static_cast<unsigned char>(a[i]) : 0;
    const unsigned char y = i < b.size() ? static_cast<unsigned char>(b[i]) : 0;
    difference = difference | (x ^ y);
  }
  return difference == 0;
}

absl::Status CheckAuthorization(absl::string_view method, bool has_authorization,
                                absl::string_view authorization, absl::string_view token) {
  if (token.empty() || IsOpenMethod(method)) return absl::OkStatus();
  if (!has_authorization) {
    return absl::UnauthenticatedError(absl::StrCat(
        method, " needs the server's token: send the metadata header "
                "\"authorization: Bearer <token>\" (the header is missing)"));
  }
  if (!absl::StartsWith(authorization, kBearerPrefix)) {
    return absl::UnauthenticatedError(absl::StrCat(
        method, ": the \"authorization\" header must be \"Bearer <token>\" (it does not start "
                "with \"Bearer \")"));
  }
  if (!ConstantTimeEquals(authorization.substr(kBearerPrefix.size()), token)) {
    return absl::UnauthenticatedError(absl::StrCat(
        method, ": the \"authorization\" header holds the wrong token (\"Bearer <token>\" must "
                "name the token in the server's --token_file)"));
  }
  return absl::OkStatus();
}

absl::Status ValidateToken(absl::string_view token, absl::string_view what) {
  if (token.size() < kMinTokenLength) {
    return absl::InvalidArgumentError(absl::StrCat(what, " holds ", token.size(),
                                                   " characters; a token needs at least ",
                                                   kMinTokenLength));
  }
  for (char c : token) {
    if (c <= ' ' || c > '~') {
      return absl::InvalidArgumentError(absl::StrCat(
          what, " holds a character that is not printable ASCII (or a space); a token must "
                "fit in an HTTP header"));
    }
  }
  return absl::OkStatus();
}

absl::StatusOr<std::string> ReadTokenFile(const std::string& path) {
  absl::StatusOr<std::string> text = ReadFile(path, "token file");
  if (!text.ok()) return text.status();
  const std::string token(absl::StripAsciiWhitespace(*text));
  const absl::Status valid = ValidateToken(token, absl::StrCat("token file ", path));
  if (!valid.ok()) return valid;
  return token;
}

absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> MakeServerCredentials(
    const SecurityOptions& options) {
  if (options.tls_cert_file.empty() != options.tls_key_file.empty()) {
    return absl::InvalidArgumentError(
        "TLS needs both --tls_cert_file and --tls_key_file (PEM), or neither");
  }
  if (!options.token.empty()) {
    const absl::Status valid = ValidateToken(options.token, "the token");
    if (!valid.ok()) return valid;
  }
  std::string cert_pem, key_pem;
  if (!options.tls_cert_file.empty()) {
    absl::StatusOr<std::string> cert = ReadFile(options.tls_cert_file, "--tls_cert_file");
    if (!cert.ok()) return cert.status();
    absl::StatusOr<std::string> key = ReadFile(options.tls_key_file, "--tls_key_file");
    if (!key.ok()) return key.status();
    if (!absl::StrContains(*cert, "-----BEGIN CERTIFICATE-----")) {
      return absl::InvalidArgumentError(absl::StrCat(
          "--tls_cert_file ", options.tls_cert_file, " holds no PEM certificate"));
    }
    if (!absl::StrContains(*key, "PRIVATE KEY-----")) {
      return absl::InvalidArgumentError(
          absl::StrCat("--tls_key_file ", options.tls_key_file, " holds no PEM private key"));
    }
    cert_pem = *std::move(cert);
    key_pem = *std::move(key);
  }
  return std::shared_ptr<grpc::ServerCredentials>(
      std::make_shared<CheckedServerCredentials>(options, cert_pem, key_pem));
}

}  // namespace don::server
