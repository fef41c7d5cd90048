#pragma once
// Command-line parsing for donctl: `donctl [global flags] GROUP [VERB] [ARGS...] [flags]`.
//
// Flags are `--name=value` or `--name value`; boolean flags take no value (`--json`). Flags may
// come before or after the command words. Every flag is declared with its kind, so a value that
// does not parse ("--steps=ten") is a usage error naming the flag, found before any RPC is made.
//
// Not thread-safe; a parse result is a plain value.

#include <algorithm>
#include <map>
#include <string>
#include <vector>

#include "absl/status/statusor.h"

namespace don::client {

/// A flag declared once: what ParseFlags accepts and what a command's --help lists.
struct FlagSpec {
  enum class Kind { kBool, kString, kInt, kDouble };
  std::string name;  ///< without the leading "--"
  Kind kind = Kind::kString;
  std::string value_name;    ///< for help: "N", "HOST:PORT"
  std::string default_text;  ///< for help; empty: none (a required flag says so in `help`)
  std::string help;          ///< one line
  bool repeated = false;     ///< may be given more than once (values kept in order)
};

/// The parsed flags and positional arguments of one command.
class ParsedArgs {
 public:
  bool Has(const std::string& name) const { return values_.count(name) > 0; }
  /// The last value of a flag, or `fallback` when it was not given.
  std::string String(const std::string& name, const std::string& fallback = "") const;
  /// Kinds were checked when parsing, so these do not fail.
  int64_t Int(const std::string& name, int64_t fallback = 0) const;
  double Double(const std::string& name, double fallback = 0) const;
  bool Bool(const std::string& name) const { return Has(name); }
  /// Every value of a repeated flag, in the order given.
  std::vector<std::string> All(const std::string& name) const;
  const std::vector<std::string>& positionals() const { return positionals_; }
  /// Drops the first `count` positionals (the command words).
  void DropLeadingPositionals(size_t count) {
    positionals_.erase(positionals_.begin(),
                       positionals_.begin() + std::min(count, positionals_.size()));
  }

 private:
  friend absl::StatusOr<ParsedArgs> ParseFlags(const std::vector<std::string>&,
                                               const std::vector<FlagSpec>&);
  std::map<std::string, std::vector<std::string>> values_;
  std::vector<std::string> positionals_;
};

/// Parses `args` (no program name) against `specs`. Everything that is not a flag or a flag's
/// value is a positional, in order; "--" ends the flags. INVALID_ARGUMENT naming the flag for an
/// unknown flag (and every known one), a missing value, a value of the wrong kind, or a repeated
/// non-repeatable flag.
absl::StatusOr<ParsedArgs> ParseFlags(const std::vector<std::string>& args,
                                      const std::vector<FlagSpec>& specs);

/// Help lines for `specs`, one per flag: "  --name=VALUE  help (default: D)".
std::string FlagHelp(const std::vector<FlagSpec>& specs);

/// "a,b,c" into exactly `count` numbers; false when the text is not that.
bool ParseNumbers(const std::string& text, size_t count, std::vector<double>* values);

}  // namespace don::client
