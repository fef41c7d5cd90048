#pragma once
// A small --key=value / --key value flag parser for the `don` tool, and the declared form of a
// flag (FlagSpec) that both the parser and a command's --help read.

#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "absl/status/statusor.h"

namespace don::tools {

/// A flag declared once: its name, the form of its value, its default as shown in help, and
/// what it does. A command's specs are both what Flags::Parse accepts and what its --help
/// lists (tools/commands.h), so the two cannot drift.
struct FlagSpec {
  std::string name;          ///< without the leading "--"
  std::string value_name;    ///< for help: "N", "DIR", "U,V"; empty: a switch, takes no value
  std::string default_text;  ///< for help; empty: none (a required flag says so in `help`)
  std::string help;          ///< one line
};

class Flags {
 public:
  /// Parses argv[first..] against `specs`: their names are the accepted flags, and the switches
  /// among them (an empty value_name) take no value. An unknown flag is INVALID_ARGUMENT naming
  /// it and every known flag.
  static absl::StatusOr<Flags> Parse(int argc, char** argv, int first,
                                     const std::vector<FlagSpec>& specs);

  bool Has(const std::string& name) const { return values_.count(name) > 0; }
  std::string String(const std::string& name, const std::string& fallback = "") const;
  absl::StatusOr<int> Int(const std::string& name, int fallback, int min, int max) const;
  absl::StatusOr<double> Double(const std::string& name, double fallback, double min,
                                double max) const;
  /// Comma-separated list.
  std::vector<std::string> List(const std::string& name) const;

 private:
  std::map<std::string, std::string> values_;
};

/// Help lines for `specs`, one per flag: "  --name VALUE  help (default: D)".
std::string FlagHelp(const std::vector<FlagSpec>& specs);

/// True when argv[first..] asks for help (--help or -h).
bool WantsHelp(int argc, char** argv, int first);

/// Scene folders from --scenes A,B,... and/or --scenes-root DIR (every child with processed/).
absl::StatusOr<std::vector<std::filesystem::path>> SceneList(const Flags& flags);
/// --scenes and --scenes-root, the flags SceneList reads, followed by `flags`.
std::vector<FlagSpec> WithSceneListFlags(std::vector<FlagSpec> flags);

}  // namespace don::tools
