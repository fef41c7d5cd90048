#pragma once
// A small --key=value / --key value flag parser for the `don` tool.

#include <filesystem>
#include <map>
#include <set>
#include <string>
#include <vector>

#include "absl/status/statusor.h"

namespace don::tools {

class Flags {
 public:
  /// Parses argv[first..]; `known` lists the accepted flag names (without dashes). Flags named
  /// in `booleans` take no value.
  static absl::StatusOr<Flags> Parse(int argc, char** argv, int first,
                                     const std::set<std::string>& known,
                                     const std::set<std::string>& booleans = {});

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

/// A flag declared once: its name, the form of its value, its default as shown in help, and
/// what it does. Commands list their specs, parse with FlagNames(specs) and print FlagHelp.
struct FlagSpec {
  std::string name;        ///< without the leading "--"
  std::string value_name;  ///< for help: "N", "DIR", "U,V"
  std::string default_text;  ///< for help; empty: no default (required or off)
  std::string help;
};

/// The names of `specs`, for Flags::Parse.
std::set<std::string> FlagNames(const std::vector<FlagSpec>& specs);

/// Help lines for `specs`, one per flag: "  --name VALUE  help (default: D)".
std::string FlagHelp(const std::vector<FlagSpec>& specs);

/// True when argv[first..] asks for help (--help or -h).
bool WantsHelp(int argc, char** argv, int first);

/// Scene folders from --scenes A,B,... and/or --scenes-root DIR (every child with processed/).
absl::StatusOr<std::vector<std::filesystem::path>> SceneList(const Flags& flags);

}  // namespace don::tools
