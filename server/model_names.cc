#include "server/model_names.h"

#include "absl/strings/escaping.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "server/resource_names.h"

namespace don::server {
namespace {

constexpr int kMaxNameLength = 63;
constexpr char kForms[] =
    "\"models/{id}\", \"models/{name}\", \"models/{name}@{label}\" or "
    "\"models/{name}/versions/{n}\"";

bool NameCharacters(const std::string& text) {
  if (text.empty() || static_cast<int>(text.size()) > kMaxNameLength) return false;
  for (size_t i = 0; i < text.size(); ++i) {
    const char c = text[i];
    const bool alnum = (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9');
    if (!alnum && !(i > 0 && (c == '-' || c == '_'))) return false;
  }
  return true;
}

bool LooksLikeId(const std::string& text) {
  if (text.size() != 16) return false;
  for (const char c : text) {
    if (!((c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'))) return false;
  }
  return true;
}

absl::Status Malformed(const std::string& field, const std::string& text, const std::string& why) {
  return absl::InvalidArgumentError(absl::StrFormat("%s: \"%s\" is not a model name (%s; use %s)",
                                                    field, absl::CHexEscape(text), why, kForms));
}

}  // namespace

absl::Status ValidateModelName(const std::string& name, const std::string& field) {
  if (!NameCharacters(name)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "%s: invalid model name \"%s\" (use 1-%d characters of [a-z0-9_-], starting with a "
        "letter or digit)",
        field, absl::CHexEscape(name), kMaxNameLength));
  }
  if (LooksLikeId(name)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "%s: model name \"%s\" has the form of a model id (16 hex digits); choose another", field,
        name));
  }
  return absl::OkStatus();
}

absl::Status ValidateModelLabel(const std::string& label, const std::string& field) {
  if (!NameCharacters(label)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "%s: invalid label \"%s\" (use 1-%d characters of [a-z0-9_-], starting with a letter or "
        "digit)",
        field, absl::CHexEscape(label), kMaxNameLength));
  }
  return absl::OkStatus();
}

absl::StatusOr<ModelReference> ParseModelReference(const std::string& text,
                                                   const std::string& field) {
  if (text.empty()) {
    return absl::InvalidArgumentError(absl::StrCat(field, " is required (", kForms, ")"));
  }
  const std::string prefix = "models/";
  if (text.compare(0, prefix.size(), prefix) != 0) {
    return Malformed(field, text, "it does not start with \"models/\"");
  }
  const std::string rest = text.substr(prefix.size());
  ModelReference reference;
  const std::string versions = "/versions/";
  if (const size_t at = rest.find('@'); at != std::string::npos) {
    reference.kind = ModelReference::Kind::kLabel;
    reference.model_name = rest.substr(0, at);
    reference.label = rest.substr(at + 1);
    if (!NameCharacters(reference.model_name)) return Malformed(field, text, "bad model name");
    if (!NameCharacters(reference.label)) return Malformed(field, text, "bad label");
    return reference;
  }
  if (const size_t at = rest.find(versions); at != std::string::npos) {
    reference.kind = ModelReference::Kind::kVersion;
    reference.model_name = rest.substr(0, at);
    const std::string digits = rest.substr(at + versions.size());
    const std::optional<int64_t> version = ParseDecimal(digits, 9);
    if (!NameCharacters(reference.model_name)) return Malformed(field, text, "bad model name");
    if (!version || *version < 1 || std::to_string(*version) != digits) {
      return Malformed(field, text,
                       "the version is a decimal number from 1, without sign, spaces or leading "
                       "zeros");
    }
    reference.version = *version;
    return reference;
  }
  if (ValidateId(rest, field).ok()) {  // ids and names share these characters
    reference.id_or_name = rest;
    return reference;
  }
  return Malformed(field, text, "bad id or model name");
}

}  // namespace don::server
