#pragma once
// The one place where internal status codes become gRPC status codes.
//
// Core code returns absl::Status; service handlers return ToGrpcStatus(status). The codes keep
// their meaning (absl's and gRPC's canonical codes are the same set), so an INVALID_ARGUMENT
// from core stays INVALID_ARGUMENT on the wire, NOT_FOUND stays NOT_FOUND, and so on. The one
// deliberate exception: an unknown absl code (not one of the 17 canonical ones) becomes UNKNOWN
// rather than being cast blindly. Messages pass through unchanged: they already name the field
// or value at fault.

#include <string>

#include "absl/status/status.h"
#include "grpcpp/support/status.h"

namespace don::server {

grpc::Status ToGrpcStatus(const absl::Status& status);

/// The inverse, for clients and tests that hold a grpc::Status.
absl::Status FromGrpcStatus(const grpc::Status& status);

/// The canonical name of a gRPC code ("OK", "NOT_FOUND", ...; "UNKNOWN" for a value outside
/// the 17 codes), as metrics label it.
std::string GrpcCodeName(grpc::StatusCode code);

}  // namespace don::server
