// The donctl command line: global flags, dispatch to a subcommand, help.

#include <algorithm>
#include <cstdlib>
#include <fstream>
#include <set>
#include <sstream>

#include "absl/strings/ascii.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "client/context.h"

namespace don::client {
namespace {

std::vector<FlagSpec> GlobalFlags() {
  using Kind = FlagSpec::Kind;
  const GlobalOptions defaults;
  return {
      {"server", Kind::kString, "HOST:PORT", defaults.server, "don_server address"},
      {"json", Kind::kBool, "", "", "machine-readable output: one JSON value on stdout"},
      {"timeout-s", Kind::kDouble, "S", absl::StrCat(defaults.timeout_s),
       "deadline of each call, seconds"},
      {"max-message-mb", Kind::kInt, "N", absl::StrCat(defaults.max_message_mb),
       "largest response accepted, MiB, 4..1024"},
      {"token", Kind::kString, "TOKEN", "$DON_TOKEN", "bearer token for mutating and robot calls"},
      {"token-file", Kind::kString, "FILE", "none", "read the bearer token from FILE"},
      {"tls-ca", Kind::kString, "FILE", "none (plaintext)",
       "connect with TLS, trusting the PEM certificate(s) in FILE"},
      {"help", Kind::kBool, "", "", "show help"},
  };
}

std::vector<Command> AllCommands() {
  std::vector<Command> all;
  for (auto group : {SceneCommands, JobCommands, ModelCommands, DescriptorCommands,
                     RobotCommands, GraspCommands}) {
    for (Command& command : group()) all.push_back(std::move(command));
  }
  return all;
}

std::string CommandName(const Command& command) {
  return command.verb.empty() ? absl::StrCat("donctl ", command.group)
                              : absl::StrCat("donctl ", command.group, " ", command.verb);
}

std::string Usage(const std::vector<Command>& commands) {
  std::string text =
      "usage: donctl [--server=HOST:PORT] [--json] COMMAND [ARGS] [FLAGS]\n\n"
      "A command-line client of the Dense Object Nets server (don_server).\n\ncommands:\n";
  size_t width = 0;
  std::vector<std::string> left;
  for (const Command& command : commands) {
    left.push_back(absl::StrCat("  ", CommandName(command).substr(7),
                                command.arguments.empty() ? "" : " ", command.arguments));
    width = std::max(width, left.back().size());
  }
  for (size_t i = 0; i < commands.size(); ++i) {
    absl::StrAppend(&text, left[i], std::string(width + 2 - left[i].size(), ' '),
                    commands[i].summary, "\n");
  }
  absl::StrAppend(&text, "\nglobal flags:\n", FlagHelp(GlobalFlags()),
                  "\nexit codes: 0 ok, 1 error, 2 bad usage, 3 not found, 4 failed precondition,\n"
                  "5 no result (grasp point found no grasp). `donctl COMMAND --help` for a "
                  "command's flags.\n");
  return text;
}

std::string CommandUsage(const Command& command) {
  return absl::StrCat("usage: ", CommandName(command),
                      command.arguments.empty() ? "" : " ", command.arguments, " [FLAGS]\n\n",
                      command.summary, "\n",
                      command.flags.empty() ? "" : "\nflags:\n", FlagHelp(command.flags),
                      "\nglobal flags:\n", FlagHelp(GlobalFlags()));
}

/// The command words (group and verb) among `args`, skipping global flags and their values.
std::vector<std::string> CommandWords(const std::vector<std::string>& args) {
  const std::vector<FlagSpec> globals = GlobalFlags();
  std::vector<std::string> words;
  for (size_t i = 0; i < args.size() && words.size() < 2; ++i) {
    const std::string& arg = args[i];
    if (arg.rfind("--", 0) == 0) {
      if (arg.find('=') != std::string::npos) continue;
      for (const FlagSpec& spec : globals) {
        if (arg == "--" + spec.name && spec.kind != FlagSpec::Kind::kBool) ++i;
      }
      continue;
    }
    words.push_back(arg);
  }
  return words;
}

std::string ReadWholeFile(const std::string& path, bool* ok) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream text;
  text << in.rdbuf();
  *ok = static_cast<bool>(in) || in.eof();
  return text.str();
}

// --token, --token-file, $DON_TOKEN (in that order) and --tls-ca into `options`.
absl::Status ReadSecurityFlags(const ParsedArgs& parsed, GlobalOptions* options) {
  if (parsed.Has("token") && parsed.Has("token-file")) {
    return absl::InvalidArgumentError("give --token or --token-file, not both");
  }
  std::string token;
  std::string source;
  if (parsed.Has("token")) {
    token = parsed.String("token");
    source = "--token";
  } else if (parsed.Has("token-file")) {
    const std::string path = parsed.String("token-file");
    bool ok = false;
    token = ReadWholeFile(path, &ok);
    if (!ok) return absl::InvalidArgumentError(absl::StrCat("--token-file ", path, " cannot be read"));
    source = absl::StrCat("--token-file ", path);
  } else if (const char* env = std::getenv("DON_TOKEN"); env != nullptr) {
    token = env;
    source = "DON_TOKEN";
  }
  token = std::string(absl::StripAsciiWhitespace(token));
  if (!source.empty() && token.empty()) {
    return absl::InvalidArgumentError(absl::StrCat(source, " holds no token"));
  }
  for (char c : token) {
    if (c <= ' ' || c > '~') {
      return absl::InvalidArgumentError(absl::StrCat(
          source, " holds a character that is not printable ASCII; a token must fit in a header"));
    }
  }
  options->token = token;
  if (parsed.Has("tls-ca")) {
    const std::string path = parsed.String("tls-ca");
    bool ok = false;
    options->tls_ca_pem = ReadWholeFile(path, &ok);
    if (!ok) return absl::InvalidArgumentError(absl::StrCat("--tls-ca ", path, " cannot be read"));
    if (options->tls_ca_pem.find("-----BEGIN CERTIFICATE-----") == std::string::npos) {
      return absl::InvalidArgumentError(
          absl::StrCat("--tls-ca ", path, " holds no PEM certificate"));
    }
  }
  return absl::OkStatus();
}

}  // namespace

int RunDonctl(const std::vector<std::string>& args, std::ostream& out, std::ostream& err,
              bool err_is_terminal) {
  const std::vector<Command> commands = AllCommands();
  std::vector<std::string> words = CommandWords(args);
  bool asked_help = std::find(args.begin(), args.end(), "--help") != args.end() ||
                    std::find(args.begin(), args.end(), "-h") != args.end();
  if (!words.empty() && words[0] == "help") {  // `donctl help [GROUP [VERB]]`
    asked_help = true;
    words.erase(words.begin());
    if (words.empty()) {
      out << Usage(commands);
      return kExitOk;
    }
  }
  if (words.empty()) {
    if (asked_help) {
      out << Usage(commands);
      return kExitOk;
    }
    err << "donctl: a command is required\n\n" << Usage(commands);
    return kExitUsage;
  }

  // The command: GROUP VERB, or GROUP alone for verb-less commands (`train`; a group may have
  // both: `train presets`).
  const Command* command = nullptr;
  const Command* verbless = nullptr;
  std::set<std::string> verbs;
  bool group_known = false;
  for (const Command& candidate : commands) {
    if (candidate.group != words[0]) continue;
    group_known = true;
    if (candidate.verb.empty()) {
      verbless = &candidate;
      continue;
    }
    verbs.insert(candidate.verb);
    if (words.size() > 1 && candidate.verb == words[1]) command = &candidate;
  }
  if (command == nullptr) command = verbless;
  if (command == nullptr) {
    if (!group_known) {
      err << "donctl: unknown command \"" << words[0] << "\"\n\n" << Usage(commands);
      return kExitUsage;
    }
    if (asked_help && words.size() == 1) {
      for (const Command& candidate : commands) {
        if (candidate.group == words[0]) out << CommandUsage(candidate) << "\n";
      }
      return kExitOk;
    }
    err << "donctl " << words[0] << ": "
        << (words.size() > 1 ? absl::StrCat("unknown subcommand \"", words[1], "\"")
                             : std::string("a subcommand is required"))
        << "; one of: " << absl::StrJoin(verbs, ", ") << "\n";
    return kExitUsage;
  }
  if (asked_help) {
    out << CommandUsage(*command);
    return kExitOk;
  }

  std::vector<FlagSpec> specs = GlobalFlags();
  specs.insert(specs.end(), command->flags.begin(), command->flags.end());
  const std::string name = CommandName(*command);
  absl::StatusOr<ParsedArgs> parsed = ParseFlags(args, specs);
  if (!parsed.ok()) {
    err << name << ": " << parsed.status().message() << "\n  hint: see `" << name
        << " --help`\n";
    return kExitUsage;
  }
  GlobalOptions options;
  options.server = parsed->String("server", options.server);
  options.json = parsed->Bool("json");
  options.timeout_s = parsed->Double("timeout-s", options.timeout_s);
  options.max_message_mb = static_cast<int>(parsed->Int("max-message-mb", options.max_message_mb));
  const absl::Status security = ReadSecurityFlags(*parsed, &options);
  Context context(options, out, err, err_is_terminal);
  context.SetCommand(name, command->field_flags);
  if (options.timeout_s <= 0) {
    return context.Fail(kExitUsage, "--timeout-s must be > 0", "");
  }
  if (options.max_message_mb < 4 || options.max_message_mb > 1024) {
    return context.Fail(kExitUsage, "--max-message-mb must be in [4, 1024]", "");
  }
  if (!security.ok()) return context.Fail(kExitUsage, std::string(security.message()), "");

  // Positionals after the command words.
  std::vector<std::string> positionals = parsed->positionals();
  const size_t skip = command->verb.empty() ? 1 : 2;
  if (positionals.size() < skip) return context.Fail(kExitUsage, "missing command words");
  const size_t count = positionals.size() - skip;
  if (count < command->min_positionals || count > command->max_positionals) {
    std::string message =
        command->arguments.empty()
            ? absl::StrCat("takes no arguments, got \"", positionals[skip], "\"")
            : absl::StrCat("expects ", command->arguments, ", got ", count, " argument",
                           count == 1 ? "" : "s");
    return context.Fail(kExitUsage, message, absl::StrCat("see `", name, " --help`"));
  }
  parsed->DropLeadingPositionals(skip);
  return command->run(context, *parsed);
}

}  // namespace don::client
