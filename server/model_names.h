#pragma once
// Model names, versions and labels as the API spells them (models.proto), parsed without the
// store. Resolution against the store is ResolveServableModel (server/model_service.h).
//
// Four forms name a model:
//   models/{id}                 one trained model (ids are 16 hex digits, from NewId)
//   models/{name}               the newest ready version of the named model
//   models/{name}@{label}       the version the label points at (e.g. "stable", "canary")
//   models/{name}/versions/{n}  version n (1, 2, ... in the order the versions registered)
// `models/{x}` is an id when a model or training job has that id, else a name: model names
// that look like ids (16 hex digits) are refused so that the two never collide.

#include <cstdint>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace don::server {

/// OK when `name` is a model name: 1-63 characters of [a-z0-9_-] starting with a letter or
/// digit, and not 16 hex digits (the form of an id). INVALID_ARGUMENT naming `field` otherwise.
absl::Status ValidateModelName(const std::string& name, const std::string& field);
/// OK when `label` is a label: the same characters as a name (16 hex digits allowed).
absl::Status ValidateModelLabel(const std::string& label, const std::string& field);

/// A parsed model reference.
struct ModelReference {
  enum class Kind {
    kIdOrName,  ///< models/{x}: `id_or_name`
    kLabel,     ///< models/{name}@{label}: `model_name`, `label`
    kVersion,   ///< models/{name}/versions/{n}: `model_name`, `version`
  };
  Kind kind = Kind::kIdOrName;
  std::string id_or_name;
  std::string model_name;
  std::string label;
  int64_t version = 0;
};

/// Parses one of the four forms. INVALID_ARGUMENT naming `field` and quoting `text` when it is
/// empty or malformed (another collection, bad characters, version 0 or not decimal digits
/// without sign or leading zeros).
absl::StatusOr<ModelReference> ParseModelReference(const std::string& text,
                                                   const std::string& field);

}  // namespace don::server
