#pragma once
// Transport security and call authorisation for don_server: optional TLS (a PEM certificate
// chain and private key) and an optional bearer token.
//
// When a token is set, every call except the read-only ones below must carry the metadata
// `authorization: Bearer <token>`; any other call fails with UNAUTHENTICATED before it reaches
// its service (no handler runs, nothing changes), and the message says whether the header is
// missing, malformed or holds the wrong token. Tokens are compared in constant time.
//
// Open without the token (default-deny: a method not on this list needs the token, so RPCs
// added later are protected until someone opens them here deliberately):
//   grpc.health.v1.Health/*                       health (overall and per service)
//   grpc.reflection.v1alpha.ServerReflection/*     server reflection (and v1)
//   don.v1.SceneService     ListScenes, GetScene, ListSceneFrames
//   don.v1.JobService       GetJob, ListJobs, WatchJob
//   don.v1.TrainingService  GetTraining, ListTrainings, WatchTraining, ListTrainingPresets
//   don.v1.ModelService     ListModels, GetModel
//   don.v1.GraspingService  GetReference, ListReferences
//   don.v1.DescriptorService ComputeDescriptors, FindBestMatch   (read models, change nothing)
// Needing the token ("mutating and robot calls"): every RobotService call (GetStatus included:
// the robot is the one physical resource, so even reading it is for token holders), and the
// create / delete / cancel / job-starting calls: CollectScenes, ImportScene, ProcessScene,
// DeleteScene, CancelJob, SubmitTraining, CancelTraining, DeleteModel, SetModelLabel,
// DeleteModelLabel, SetReference, DeleteReference, GraspPoint (drives the robot).
//
// The check runs as the C core's auth metadata processor on the listening port's credentials
// (insecure or TLS): it sees the call's `:path` and metadata before the call is dispatched.
// (gRPC 1.51's C++ server interceptors cannot fail a call, and its C++
// InsecureServerCredentials refuses an AuthMetadataProcessor.)
//
// Thread-safe: the processor keeps only immutable state.

#include <memory>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "grpcpp/security/server_credentials.h"

namespace don::server {

struct SecurityOptions {
  /// PEM files of the server's certificate chain and private key; both or neither (plaintext).
  std::string tls_cert_file;
  std::string tls_key_file;
  /// The bearer token; empty: no token is required.
  std::string token;
};

/// True when `method` ("/don.v1.SceneService/ListScenes") may be called without the token.
bool IsOpenMethod(absl::string_view method);

/// Compares two strings in time that depends only on their lengths.
bool ConstantTimeEquals(absl::string_view a, absl::string_view b);

/// The check applied to one call: OK when `method` is open or `authorization` (the header's
/// value; `has_authorization` false when the header is absent) is "Bearer <token>";
/// UNAUTHENTICATED naming the problem otherwise.
absl::Status CheckAuthorization(absl::string_view method, bool has_authorization,
                                absl::string_view authorization, absl::string_view token);

/// Reads a token file: its content without surrounding whitespace. INVALID_ARGUMENT if it cannot
/// be read, is shorter than 16 characters or holds characters other than printable ASCII
/// without spaces (it must fit in an HTTP/2 header value).
absl::StatusOr<std::string> ReadTokenFile(const std::string& path);
/// The same checks for a token given directly (`what` names its source in messages).
absl::Status ValidateToken(absl::string_view token, absl::string_view what);

/// The listening port's credentials for `options`. INVALID_ARGUMENT for one TLS file without
/// the other, an unreadable file, or a file that is not PEM.
absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> MakeServerCredentials(
    const SecurityOptions& options);

}  // namespace don::server
