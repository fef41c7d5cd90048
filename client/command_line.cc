#include "client/command_line.h"

#include <algorithm>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"

namespace don::client {
namespace {

const FlagSpec* FindSpec(const std::vector<FlagSpec>& specs, const std::string& name) {
  for (const FlagSpec& spec : specs) {
    if (spec.name == name) return &spec;
  }
  return nullptr;
}

absl::Status CheckKind(const FlagSpec& spec, const std::string& value) {
  switch (spec.kind) {
    case FlagSpec::Kind::kInt: {
      int64_t parsed = 0;
      if (!absl::SimpleAtoi(value, &parsed)) {
        return absl::InvalidArgumentError(
            absl::StrFormat("--%s: \"%s\" is not an integer", spec.name, value));
      }
      break;
    }
    case FlagSpec::Kind::kDouble: {
      double parsed = 0;
      if (!absl::SimpleAtod(value, &parsed)) {
        return absl::InvalidArgumentError(
            absl::StrFormat("--%s: \"%s\" is not a number", spec.name, value));
      }
      break;
    }
    case FlagSpec::Kind::kBool:
    case FlagSpec::Kind::kString:
      break;
  }
  return absl::OkStatus();
}

}  // namespace

std::string ParsedArgs::String(const std::string& name, const std::string& fallback) const {
  auto it = values_.find(name);
  return it == values_.end() || it->second.empty() ? fallback : it->second.back();
}

int64_t ParsedArgs::Int(const std::string& name, int64_t fallback) const {
  int64_t value = fallback;
  if (Has(name) && !absl::SimpleAtoi(String(name), &value)) return fallback;
  return value;
}

double ParsedArgs::Double(const std::string& name, double fallback) const {
  double value = fallback;
  if (Has(name) && !absl::SimpleAtod(String(name), &value)) return fallback;
  return value;
}

std::vector<std::string> ParsedArgs::All(const std::string& name) const {
  auto it = values_.find(name);
  return it == values_.end() ? std::vector<std::string>{} : it->second;
}

absl::StatusOr<ParsedArgs> ParseFlags(const std::vector<std::string>& args,
                                      const std::vector<FlagSpec>& specs) {
  ParsedArgs parsed;
  bool flags_done = false;
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& arg = args[i];
    if (flags_done || arg.size() < 3 || arg.rfind("--", 0) != 0) {
      if (arg == "--" && !flags_done) {
        flags_done = true;
        continue;
      }
      parsed.positionals_.push_back(arg);
      continue;
    }
    std::string name = arg.substr(2);
    std::string value;
    bool has_value = false;
    if (const size_t equals = name.find('='); equals != std::string::npos) {
      value = name.substr(equals + 1);
      name = name.substr(0, equals);
      has_value = true;
    }
    const FlagSpec* spec = FindSpec(specs, name);
    if (spec == nullptr) {
      std::vector<std::string> known;
      for (const FlagSpec& candidate : specs) known.push_back(candidate.name);
      std::sort(known.begin(), known.end());
      return absl::InvalidArgumentError(
          absl::StrCat("unknown flag --", name, " (known: --", absl::StrJoin(known, ", --"), ")"));
    }
    if (spec->kind == FlagSpec::Kind::kBool) {
      if (has_value && value != "true" && value != "false") {
        return absl::InvalidArgumentError(
            absl::StrFormat("--%s takes no value (or =true / =false), got \"%s\"", name, value));
      }
      if (has_value && value == "false") {
        parsed.values_.erase(name);
        continue;
      }
      value = "true";
    } else if (!has_value) {
      if (i + 1 >= args.size()) {
        return absl::InvalidArgumentError(absl::StrCat(
            "--", name, " needs a value", spec->value_name.empty() ? "" : " (", spec->value_name,
            spec->value_name.empty() ? "" : ")"));
      }
      value = args[++i];
    }
    if (absl::Status kind = CheckKind(*spec, value); !kind.ok()) return kind;
    std::vector<std::string>& values = parsed.values_[name];
    if (!values.empty() && !spec->repeated && spec->kind != FlagSpec::Kind::kBool) {
      return absl::InvalidArgumentError(absl::StrCat("--", name, " was given more than once"));
    }
    values.push_back(value);
  }
  return parsed;
}

std::string FlagHelp(const std::vector<FlagSpec>& specs) {
  std::vector<std::string> left;
  size_t width = 0;
  for (const FlagSpec& spec : specs) {
    std::string text = absl::StrCat("  --", spec.name);
    if (spec.kind != FlagSpec::Kind::kBool) {
      absl::StrAppend(&text, "=", spec.value_name.empty() ? "VALUE" : spec.value_name);
    }
    if (spec.repeated) absl::StrAppend(&text, " ...");
    width = std::max(width, text.size());
    left.push_back(std::move(text));
  }
  std::string help;
  for (size_t i = 0; i < specs.size(); ++i) {
    absl::StrAppend(&help, left[i], std::string(width + 2 - left[i].size(), ' '), specs[i].help,
                    specs[i].default_text.empty() ? "" : " (default: ", specs[i].default_text,
                    specs[i].default_text.empty() ? "" : ")", "\n");
  }
  return help;
}

bool ParseNumbers(const std::string& text, size_t count, std::vector<double>* values) {
  values->clear();
  for (absl::string_view part : absl::StrSplit(text, ',')) {
    double value = 0;
    if (!absl::SimpleAtod(part, &value)) return false;
    values->push_back(value);
  }
  return values->size() == count;
}

}  // namespace don::client
