// don_server: the Dense Object Nets gRPC server.
//
//   don_server --data_dir=DIR [--address=127.0.0.1:50051] [--robot=sim|bridge:HOST:PORT]
//              [--camera_scale=1]
//              [--max_message_mb=64] [--shutdown_grace_s=2] [--port_file=PATH]
//              [--training_jobs=1] [--model_cache_mb=2048] [--torch_threads=2]
//              [--sim_mount_error_mm=0] [--sim_mount_error_deg=0] [--sim_mount_seed=1]
//              [--tls_cert_file=PEM --tls_key_file=PEM] [--token_file=PATH] [--training_nice=10]
//              [--adaptive_training_threads[=true|false]]
//              [--metrics_address=127.0.0.1:0] [--metrics_port_file=PATH]
//              [--allow_insecure_remote[=true|false]] [--max_watch_streams=64]
//              [--max_watch_streams_per_client=16] [--max_image_pixels_factor=4]
//              [--descriptor_max_batch=8] [--descriptor_batch_delay_ms=2]
//              [--descriptor_max_queue=64]
//              [--job_store=sqlite|postgresql://USER@HOST:PORT/DB] [--server_id=ID]
//              [--robot_id=ID] [--job_lease_s=15] [--advertise_host=127.0.0.1]
//
// --robot: the simulated robot in this process (sim, the default; --camera_scale applies to it)
// or a remote robot behind a RobotBridge gRPC server (bridge:HOST:PORT; see
// proto/don/v1/robot_bridge.proto), which must answer within 5 s of the start.
// Listens on loopback by default. Security (server/auth.h): --tls_cert_file and --tls_key_file
// serve TLS instead of plaintext; --token_file (or, without it, the environment variable
// DON_SERVER_TOKEN) requires `authorization: Bearer <token>` on every mutating and robot call.
// Training threads run --training_nice levels nicer than the rest (server/thread_priority.h), so
// interactive calls keep the CPU while training runs; with --adaptive_training_threads (the
// default) a training job runs on fewer threads while other processes keep cores busy
// (core/training/thread_governor.h), since its threads' barriers would wait for the one that
// shares a busy core.
//
// SIGTERM or SIGINT shut it down gracefully: running robot jobs stop at once and are recorded
// INTERRUPTED, running training jobs checkpoint and are queued to resume on the next start, then
// calls in flight get up to --shutdown_grace_s (the exit takes that long while idle clients keep
// connections open). Logs are one line per event
// (logfmt) on stderr. --port_file writes the bound port (useful with --address=127.0.0.1:0).
// --metrics_address serves Prometheus metrics at http://HOST:PORT/metrics (server/metrics.h;
// loopback and a free port by default, empty: none); --metrics_port_file writes its bound port.
// --address is parsed strictly (server/listen_address.h); a non-loopback address without a token
// or TLS is refused unless --allow_insecure_remote is given (then it logs a warning). A port
// another server listens on makes the start fail (SO_REUSEPORT off). --max_watch_streams and
// --max_watch_streams_per_client cap the WatchJob + WatchTraining streams open in the whole
// server and per client host (server/stream_limiter.h; RESOURCE_EXHAUSTED past them).
// --max_image_pixels_factor caps uploaded images of the descriptor calls at that many times the
// pixels of the model's training resolution (INVALID_ARGUMENT past it).
// --descriptor_max_batch gathers up to that many concurrent descriptor inferences on one model
// (images of one size) into one forward pass, waiting at most --descriptor_batch_delay_ms for a
// batch to fill (1: no batching, one call at a time); --descriptor_max_queue calls may wait per
// model, more are RESOURCE_EXHAUSTED (server/descriptor_batcher.h).
// --job_store: where jobs live: sqlite (the default, <data_dir>/don.db, one server) or a
// PostgreSQL database several servers share as one queue (docs/scale.md). Then --server_id names
// this server in claims (default: the host name), --robot_id the robot it owns (robot jobs
// submitted here run only on a server with that id; default sim@SERVER_ID or
// bridge:HOST:PORT), and a dead server's jobs are re-claimed --job_lease_s after its last
// heartbeat (1..600). --advertise_host: the name or address other servers reach this one at,
// where rank 0 of a data-parallel training job claimed here hosts the ranks' rendezvous
// (default 127.0.0.1: servers of one host).
// Exit codes: 0 after a clean shutdown, 2 for bad flags, 1 when the server cannot start.

#include <signal.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <set>
#include <string>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "core/common/allocator_policy.h"
#include "core/model/model_config.h"
#include "server/log.h"
#include "server/server.h"

namespace {

constexpr char kUsage[] =
    "usage: don_server --data_dir=DIR [--address=HOST:PORT] [--robot=sim|bridge:HOST:PORT]\n"
    "                  [--camera_scale=S] [--max_message_mb=N] [--shutdown_grace_s=S]\n"
    "                  [--port_file=PATH] [--training_jobs=N] [--model_cache_mb=N]\n"
    "                  [--torch_threads=N] [--torch_device=cpu|cuda|cuda:N]\n"
    "                  [--sim_mount_error_mm=MM]\n"
    "                  [--sim_mount_error_deg=DEG] [--sim_mount_seed=N]\n"
    "                  [--tls_cert_file=PEM --tls_key_file=PEM] [--token_file=PATH]\n"
    "                  [--training_nice=N] [--adaptive_training_threads[=true|false]]\n"
    "                  [--metrics_address=HOST:PORT|''] [--metrics_port_file=PATH]\n"
    "                  [--allow_insecure_remote[=true|false]] [--max_watch_streams=N]\n"
    "                  [--max_watch_streams_per_client=N] [--max_image_pixels_factor=X]\n"
    "                  [--descriptor_max_batch=N] [--descriptor_batch_delay_ms=MS]\n"
    "                  [--descriptor_max_queue=N]\n"
    "                  [--job_store=sqlite|postgresql://USER@HOST:PORT/DB]\n"
    "                  [--server_id=ID] [--robot_id=ID] [--job_lease_s=S]\n"
    "                  [--advertise_host=HOST]\n";

int Fail(const std::string& message, int code) {
  std::fprintf(stderr, "don_server: %s\n%s", message.c_str(), code == 2 ? kUsage : "");
  return code;
}

using Flags = std::map<std::string, std::string>;

// --name=value or --name value into `flags` (the defaults first); --help sets *help.
absl::Status ParseFlags(int argc, char** argv, Flags& flags, bool* help) {
  const std::map<std::string, std::string> defaults = {{"address", "127.0.0.1:50051"},
                                                       {"data_dir", ""},
                                                       {"robot", "sim"},
                                                       {"camera_scale", "1"},
                                                       {"max_message_mb", "64"},
                                                       {"port_file", ""},
                                                       {"shutdown_grace_s", "2"},
                                                       {"training_jobs", "1"},
                                                       {"model_cache_mb", "2048"},
                                                       {"torch_threads", "2"},
                                                       {"torch_device", "cpu"},
                                                       {"tls_cert_file", ""},
                                                       {"tls_key_file", ""},
                                                       {"token_file", ""},
                                                       {"training_nice", "10"},
                                                       {"adaptive_training_threads", "true"},
                                                       {"sim_mount_error_mm", "0"},
                                                       {"sim_mount_error_deg", "0"},
                                                       {"sim_mount_seed", "1"},
                                                       {"metrics_address", "127.0.0.1:0"},
                                                       {"metrics_port_file", ""},
                                                       {"allow_insecure_remote", "false"},
                                                       {"max_watch_streams", "64"},
                                                       {"max_watch_streams_per_client", "16"},
                                                       {"max_image_pixels_factor", "4"},
                                                       {"descriptor_max_batch", "8"},
                                                       {"descriptor_batch_delay_ms", "2"},
                                                       {"descriptor_max_queue", "64"},
                                                       {"job_store", "sqlite"},
                                                       {"server_id", ""},
                                                       {"robot_id", ""},
                                                       {"job_lease_s", "15"},
                                                       {"advertise_host", "127.0.0.1"}};
  // Boolean flags: bare (--name) means true; --name=false, --name true|false as well.
  const std::set<std::string> booleans = {"allow_insecure_remote", "adaptive_training_threads"};
  flags = defaults;
  for (int i = 1; i < argc; ++i) {
    std::string arg = argv[i];
    if (arg == "--help" || arg == "-h") {
      *help = true;
      return absl::OkStatus();
    }
    if (arg.rfind("--", 0) != 0)
      return absl::InvalidArgumentError(absl::StrCat("unexpected argument ", arg));
    arg = arg.substr(2);
    std::string value;
    const size_t equals = arg.find('=');
    if (equals != std::string::npos) {
      value = arg.substr(equals + 1);
      arg = arg.substr(0, equals);
    } else if (booleans.count(arg) != 0) {
      const bool next_is_value = i + 1 < argc && (std::string(argv[i + 1]) == "true" ||
                                                  std::string(argv[i + 1]) == "false");
      value = next_is_value ? argv[++i] : "true";
    } else if (i + 1 < argc) {
      value = argv[++i];
    } else {
      return absl::InvalidArgumentError(absl::StrCat("--", arg, " needs a value"));
    }
    if (defaults.count(arg) == 0)
      return absl::InvalidArgumentError(absl::StrCat("unknown flag --", arg));
    flags[arg] = value;
  }

  return absl::OkStatus();
}

// The stream, upload and batching limits of `flags`.
absl::Status LimitsFromFlags(Flags& flags, don::server::ServerOptions* options) {
  options->address = flags["address"];
  options->data_dir = flags["data_dir"];
  options->robot = flags["robot"];
  options->metrics_address = flags["metrics_address"];
  if (flags["allow_insecure_remote"] != "true" && flags["allow_insecure_remote"] != "false") {
    return absl::InvalidArgumentError(
        absl::StrCat("--allow_insecure_remote=", flags["allow_insecure_remote"],
                     ": give true or false (or the bare flag for true)"));
  }
  options->allow_insecure_remote = flags["allow_insecure_remote"] == "true";
  if (!absl::SimpleAtoi(flags["max_watch_streams"], &options->watch_streams.max_streams) ||
      !absl::SimpleAtoi(flags["max_watch_streams_per_client"],
                        &options->watch_streams.max_streams_per_client)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "--max_watch_streams=", flags["max_watch_streams"], " and --max_watch_streams_per_client=",
        flags["max_watch_streams_per_client"], " must be integers"));
  }
  if (absl::Status limits = don::server::ValidateStreamLimits(options->watch_streams);
      !limits.ok()) {
    return absl::InvalidArgumentError(std::string(limits.message()));
  }
  if (!absl::SimpleAtod(flags["max_image_pixels_factor"], &options->max_image_pixels_factor) ||
      !(options->max_image_pixels_factor > 0 && options->max_image_pixels_factor <= 1024)) {
    return absl::InvalidArgumentError(
        absl::StrCat("--max_image_pixels_factor=", flags["max_image_pixels_factor"],
                     ": give a number in (0, 1024]"));
  }
  double batch_delay_ms = 0;
  if (!absl::SimpleAtoi(flags["descriptor_max_batch"], &options->descriptor_batching.max_batch) ||
      !absl::SimpleAtod(flags["descriptor_batch_delay_ms"], &batch_delay_ms) ||
      !absl::SimpleAtoi(flags["descriptor_max_queue"], &options->descriptor_batching.max_queue) ||
      !(batch_delay_ms >= 0 && batch_delay_ms <= 1000)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "--descriptor_max_batch=", flags["descriptor_max_batch"],
        " and --descriptor_max_queue=", flags["descriptor_max_queue"],
        " must be integers, --descriptor_batch_delay_ms=", flags["descriptor_batch_delay_ms"],
        " a number in [0, 1000]"));
  }
  options->descriptor_batching.max_delay =
      std::chrono::microseconds(static_cast<int64_t>(batch_delay_ms * 1000));
  if (absl::Status batching =
          don::server::ValidateDescriptorBatcherOptions(options->descriptor_batching);
      !batching.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("--", batching.message()));
  }
  return absl::OkStatus();
}

// The rest of the options; *grace_s: --shutdown_grace_s.
absl::Status OptionsFromFlags(Flags& flags, don::server::ServerOptions* options, double* grace_s) {
  int max_message_mb = 0;
  if (!absl::SimpleAtod(flags["camera_scale"], &options->camera_scale)) {
    return absl::InvalidArgumentError("--camera_scale must be a number in (0, 1]");
  }
  if (!absl::SimpleAtoi(flags["max_message_mb"], &max_message_mb) || max_message_mb < 4 ||
      max_message_mb > 1024) {
    return absl::InvalidArgumentError("--max_message_mb must be an integer in [4, 1024]");
  }
  options->max_message_bytes = max_message_mb << 20;
  if (!absl::SimpleAtod(flags["shutdown_grace_s"], grace_s) ||
      !(*grace_s >= 0 && *grace_s <= 600)) {
    return absl::InvalidArgumentError("--shutdown_grace_s must be a number of seconds in [0, 600]");
  }
  if (!absl::SimpleAtoi(flags["training_jobs"], &options->training_jobs) ||
      options->training_jobs < 1 || options->training_jobs > 64) {
    return absl::InvalidArgumentError("--training_jobs must be an integer in [1, 64]");
  }
  int64_t model_cache_mb = 0;
  if (!absl::SimpleAtoi(flags["model_cache_mb"], &model_cache_mb) || model_cache_mb < 1 ||
      model_cache_mb > (int64_t{1} << 20)) {
    return absl::InvalidArgumentError("--model_cache_mb must be an integer in [1, 1048576]");
  }
  options->model_cache_bytes = model_cache_mb << 20;
  if (!absl::SimpleAtoi(flags["torch_threads"], &options->torch_threads) ||
      options->torch_threads < 1 || options->torch_threads > 256) {
    return absl::InvalidArgumentError("--torch_threads must be an integer in [1, 256]");
  }
  options->torch_device = flags["torch_device"];
  if (absl::Status device = don::model::ValidateDeviceName(options->torch_device); !device.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("--torch_device: ", device.message()));
  }
  if (!absl::SimpleAtod(flags["sim_mount_error_mm"], &options->sim_mount_error_mm) ||
      !(options->sim_mount_error_mm >= 0 && options->sim_mount_error_mm <= 100)) {
    return absl::InvalidArgumentError(
        "--sim_mount_error_mm must be a number of millimetres in [0, 100]");
  }
  if (!absl::SimpleAtod(flags["sim_mount_error_deg"], &options->sim_mount_error_deg) ||
      !(options->sim_mount_error_deg >= 0 && options->sim_mount_error_deg <= 30)) {
    return absl::InvalidArgumentError(
        "--sim_mount_error_deg must be a number of degrees in [0, 30]");
  }
  if (!absl::SimpleAtoi(flags["sim_mount_seed"], &options->sim_mount_seed)) {
    return absl::InvalidArgumentError("--sim_mount_seed must be a non-negative integer");
  }
  if (flags["adaptive_training_threads"] != "true" &&
      flags["adaptive_training_threads"] != "false") {
    return absl::InvalidArgumentError(
        absl::StrCat("--adaptive_training_threads=", flags["adaptive_training_threads"],
                     ": give true or false (or the bare flag for true)"));
  }
  options->adaptive_training_threads = flags["adaptive_training_threads"] == "true";
  if (!absl::SimpleAtoi(flags["training_nice"], &options->training_nice) ||
      options->training_nice < 0 || options->training_nice > 19) {
    return absl::InvalidArgumentError(
        "--training_nice must be an integer in [0, 19] (0: training at the priority "
        "of interactive calls)");
  }
  options->job_store = flags["job_store"];
  options->server_id = flags["server_id"];
  options->robot_id = flags["robot_id"];
  double job_lease_s = 0;
  if (!absl::SimpleAtod(flags["job_lease_s"], &job_lease_s) ||
      !(job_lease_s >= 1 && job_lease_s <= 600)) {
    return absl::InvalidArgumentError("--job_lease_s must be a number of seconds in [1, 600]");
  }
  options->job_lease_ms = static_cast<int>(job_lease_s * 1000);
  options->advertise_host = flags["advertise_host"];
  if (options->data_dir.empty()) return absl::InvalidArgumentError("--data_dir is required");
  options->security.tls_cert_file = flags["tls_cert_file"];
  options->security.tls_key_file = flags["tls_key_file"];
  if (!flags["token_file"].empty()) {
    absl::StatusOr<std::string> token = don::server::ReadTokenFile(flags["token_file"]);
    if (!token.ok())
      return absl::InvalidArgumentError(absl::StrCat("--token_file: ", token.status().message()));
    options->security.token = *token;
  } else if (const char* token = std::getenv("DON_SERVER_TOKEN"); token != nullptr && *token) {
    const absl::Status valid = don::server::ValidateToken(token, "DON_SERVER_TOKEN");
    if (!valid.ok()) return absl::InvalidArgumentError(std::string(valid.message()));
    options->security.token = token;
  }

  return absl::OkStatus();
}

}  // namespace

int main(int argc, char** argv) {
  // Descriptor inference and training jobs reuse freed memory (core/common/allocator_policy.h).
  don::common::UseCachingMallocPolicy();
  Flags flags;
  bool help = false;
  don::server::ServerOptions options;
  double grace_s = 0;
  if (absl::Status parsed = ParseFlags(argc, argv, flags, &help); !parsed.ok()) {
    return Fail(std::string(parsed.message()), 2);
  }
  if (help) {
    std::fputs(kUsage, stdout);
    return 0;
  }
  if (absl::Status limits = LimitsFromFlags(flags, &options); !limits.ok()) {
    return Fail(std::string(limits.message()), 2);
  }
  if (absl::Status parsed = OptionsFromFlags(flags, &options, &grace_s); !parsed.ok()) {
    return Fail(std::string(parsed.message()), 2);
  }

  // Block the shutdown signals in every thread (the server's threads inherit the mask) and
  // wait for them here.
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGTERM);
  sigaddset(&signals, SIGINT);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);

  auto server = don::server::DonServer::Start(options);
  if (!server.ok()) {
    don::server::LogEvent("server_start_failed", {{"error", server.status().ToString()}},
                          don::server::LogLevel::kError);
    return Fail(server.status().ToString(),
                server.status().code() == absl::StatusCode::kInvalidArgument ? 2 : 1);
  }
  // Each port file appears complete or not at all (written, then renamed).
  const auto write_port_file = [](const std::string& path, int port) {
    if (path.empty()) return;
    const std::string temp = path + ".tmp";
    {
      std::ofstream out(temp);
      out << port << "\n";
    }
    std::rename(temp.c_str(), path.c_str());
  };
  // The metrics port first: a test that waits for --port_file then finds both.
  write_port_file(flags["metrics_port_file"], (*server)->metrics_port());
  write_port_file(flags["port_file"], (*server)->port());
  int signal_number = 0;
  sigwait(&signals, &signal_number);
  don::server::LogEvent("signal", {{"signal", signal_number == SIGTERM ? "SIGTERM" : "SIGINT"}});
  (*server)->Shutdown(std::chrono::milliseconds(static_cast<int64_t>(grace_s * 1000)));
  return 0;
}
