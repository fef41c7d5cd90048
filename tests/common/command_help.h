#pragma once
// Reading the help and usage errors of the `don` and `donctl` command lines, for the tests that
// check every command's --help lists every flag its parser accepts (issue 27). The commands come
// from the tools' own `--help` and the accepted flags from their parsers' unknown-flag message
// ("unknown flag --x (known: --a, --b)"), so a command or flag added later is checked without
// editing the tests.

#include <algorithm>
#include <string>
#include <vector>

#include "absl/strings/ascii.h"
#include "absl/strings/match.h"
#include "absl/strings/str_split.h"
#include "absl/strings/strip.h"

namespace don::testing {

/// A flag name no command accepts, to draw the unknown-flag message.
inline constexpr char kNoSuchFlag[] = "no-such-flag-for-the-help-test";

/// The left column of each line of the "commands:" section of a tool's --help, up to the
/// first blank line: "scenes import FOLDER" of "  scenes import FOLDER  upload a scene ...".
inline std::vector<std::string> CommandColumn(const std::string& usage) {
  std::vector<std::string> commands;
  const size_t start = usage.find("\ncommands:\n");
  if (start == std::string::npos) return commands;
  for (absl::string_view line : absl::StrSplit(absl::string_view(usage).substr(start + 11), '\n')) {
    if (absl::StripAsciiWhitespace(line).empty()) break;
    if (!absl::ConsumePrefix(&line, "  ")) break;
    commands.emplace_back(line.substr(0, line.find("  ")));
  }
  return commands;
}

/// The command words of a CommandColumn entry: its leading lower-case words ("scenes import"
/// of "scenes import FOLDER", "robot gripper" of "robot gripper open|close").
inline std::vector<std::string> CommandWords(const std::string& entry) {
  std::vector<std::string> words;
  for (absl::string_view word : absl::StrSplit(entry, ' ')) {
    const bool lower = !word.empty() && std::all_of(word.begin(), word.end(), [](char c) {
      return absl::ascii_islower(c) || c == '-';
    });
    if (!lower) break;
    words.emplace_back(word);
  }
  return words;
}

/// The flag names of "unknown flag --x (known: --a, --b)" in `error`; empty when there is none.
inline std::vector<std::string> KnownFlags(const std::string& error) {
  const size_t start = error.find("(known: --");
  if (start == std::string::npos) return {};
  const size_t end = error.find(')', start);
  if (end == std::string::npos) return {};
  return absl::StrSplit(error.substr(start + 10, end - start - 10), ", --");
}

/// The line of `help` that documents --`flag` ("  --flag VALUE  ..." or "  --flag=VALUE  ..."),
/// or empty.
inline std::string FlagLine(const std::string& help, const std::string& flag) {
  for (absl::string_view line : absl::StrSplit(help, '\n')) {
    if (!absl::ConsumePrefix(&line, "  --") || !absl::ConsumePrefix(&line, flag)) continue;
    if (!line.empty() && (line[0] == ' ' || line[0] == '=')) return std::string(line);
  }
  return "";
}

/// Whether a FlagLine takes a value: "=VALUE" (donctl) or " VALUE" (don) right after the name;
/// a switch's name is followed by the padding before its help.
inline bool TakesValue(const std::string& flag_line) {
  return absl::StartsWith(flag_line, "=") ||
         (flag_line.size() > 1 && flag_line[0] == ' ' && flag_line[1] != ' ');
}

/// A valued flag's line states its default or that it is required.
inline bool StatesDefault(const std::string& flag_line) {
  return absl::StrContains(flag_line, "(default: ") || absl::StrContains(flag_line, "required");
}

}  // namespace don::testing
