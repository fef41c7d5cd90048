#include "tools/flags.h"

#include <algorithm>
#include <cstdlib>
#include <cstring>
#include <filesystem>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"

namespace don::tools {

absl::StatusOr<Flags> Flags::Parse(int argc, char** argv, int first,
                                   const std::vector<FlagSpec>& specs) {
  std::map<std::string, const FlagSpec*> by_name;
  for (const FlagSpec& spec : specs) by_name[spec.name] = &spec;
  Flags flags;
  for (int i = first; i < argc; ++i) {
    std::string arg = argv[i];
    if (arg.rfind("--", 0) != 0) {
      return absl::InvalidArgumentError(absl::StrCat("unexpected argument '", arg, "'"));
    }
    arg = arg.substr(2);
    std::string value;
    const size_t equals = arg.find('=');
    if (equals != std::string::npos) {
      value = arg.substr(equals + 1);
      arg = arg.substr(0, equals);
    }
    const auto spec = by_name.find(arg);
    if (spec == by_name.end()) {
      std::vector<std::string> known;
      for (const auto& [name, unused] : by_name) known.push_back(name);
      return absl::InvalidArgumentError(
          absl::StrCat("unknown flag --", arg, " (known: --", absl::StrJoin(known, ", --"), ")"));
    }
    if (equals == std::string::npos) {
      if (spec->second->value_name.empty()) {
        value = "true";
      } else if (i + 1 < argc) {
        value = argv[++i];
      } else {
        return absl::InvalidArgumentError(absl::StrCat("flag --", arg, " needs a value"));
      }
    }
    flags.values_[arg] = value;
  }
  return flags;
}

std::string Flags::String(const std::string& name, const std::string& fallback) const {
  auto it = values_.find(name);
  return it == values_.end() ? fallback : it->second;
}

absl::StatusOr<int> Flags::Int(const std::string& name, int fallback, int min, int max) const {
  auto it = values_.find(name);
  if (it == values_.end()) return fallback;
  int value;
  if (!absl::SimpleAtoi(it->second, &value) || value < min || value > max) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "--%s=%s: expected an integer in [%d, %d]", name, it->second, min, max));
  }
  return value;
}

absl::StatusOr<double> Flags::Double(const std::string& name, double fallback, double min,
                                     double max) const {
  auto it = values_.find(name);
  if (it == values_.end()) return fallback;
  double value;
  if (!absl::SimpleAtod(it->second, &value) || !(value >= min && value <= max)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "--%s=%s: expected a number in [%g, %g]", name, it->second, min, max));
  }
  return value;
}

std::string FlagHelp(const std::vector<FlagSpec>& specs) {
  size_t width = 0;
  for (const FlagSpec& spec : specs) {
    width = std::max(width, spec.name.size() + spec.value_name.size() + 3);
  }
  std::string text;
  for (const FlagSpec& spec : specs) {
    const std::string left = absl::StrCat("--", spec.name, " ", spec.value_name);
    absl::StrAppendFormat(&text, "  %-*s  %s%s\n", static_cast<int>(width), left, spec.help,
                          spec.default_text.empty()
                              ? ""
                              : absl::StrCat(" (default: ", spec.default_text, ")"));
  }
  return text;
}

bool WantsHelp(int argc, char** argv, int first) {
  for (int i = first; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--help") || !std::strcmp(argv[i], "-h")) return true;
  }
  return false;
}

std::vector<std::string> Flags::List(const std::string& name) const {
  auto it = values_.find(name);
  if (it == values_.end()) return {};
  return absl::StrSplit(it->second, ',', absl::SkipEmpty());
}

// Scene folders from --scenes A,B,... and/or --scenes-root DIR (every child with processed/).
absl::StatusOr<std::vector<std::filesystem::path>> SceneList(const Flags& flags) {
  std::vector<std::filesystem::path> scenes;
  for (const auto& s : flags.List("scenes")) scenes.emplace_back(s);
  const std::string root = flags.String("scenes-root");
  if (!root.empty()) {
    if (!std::filesystem::is_directory(root)) {
      return absl::InvalidArgumentError(absl::StrCat("--scenes-root ", root, " is not a folder"));
    }
    std::vector<std::filesystem::path> found;
    for (const auto& entry : std::filesystem::directory_iterator(root)) {
      if (std::filesystem::is_directory(entry.path() / "processed")) found.push_back(entry.path());
    }
    std::sort(found.begin(), found.end());
    scenes.insert(scenes.end(), found.begin(), found.end());
  }
  if (scenes.empty()) {
    return absl::InvalidArgumentError("give scenes with --scenes A,B,... or --scenes-root DIR");
  }
  return scenes;
}

std::vector<FlagSpec> WithSceneListFlags(std::vector<FlagSpec> flags) {
  flags.insert(
      flags.begin(),
      {{"scenes", "A,B", "", "processed scene folders (--scenes and/or --scenes-root is required)"},
       {"scenes-root", "DIR", "none", "every folder below DIR that holds processed/"}});
  return flags;
}

}  // namespace don::tools
