// don_robot_bridge: serves the simulated robot over the RobotBridge protocol
// (proto/don/v1/robot_bridge.proto), the reference implementation for real-robot integrators
// and the other end of don_server --robot=bridge:HOST:PORT in tests.
//
//   don_robot_bridge [--address=127.0.0.1:50061] [--camera_scale=1] [--seed=1]
//                    [--objects=NAME,NAME...] [--deformation=0] [--max_message_mb=64]
//                    [--port_file=PATH] [--allow_insecure_remote=false]
//
// The simulated world is built as don_server builds its sim backend (server/robot_backend.h),
// plus --objects placed on the table at random (seeded by --seed) so the camera sees something.
// Listens on loopback by default; a non-loopback address needs --allow_insecure_remote=true (the
// protocol has no token or TLS), and a port already in use is an error (no SO_REUSEPORT). SIGTERM or SIGINT stop it. --port_file writes the bound port
// (useful with --address=127.0.0.1:0). Exit codes: 0 after SIGTERM/SIGINT, 2 for bad flags,
// 1 when it cannot start.

#include <signal.h>

#include <cstdio>
#include <fstream>
#include <map>
#include <string>
#include <vector>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "grpcpp/grpcpp.h"
#include "server/listen_address.h"
#include "server/log.h"
#include "server/robot_backend.h"
#include "server/robot_bridge_service.h"

namespace {

constexpr char kUsage[] =
    "usage: don_robot_bridge [--address=HOST:PORT] [--camera_scale=S] [--seed=N]\n"
    "                        [--objects=NAME,NAME...] [--deformation=D] [--max_message_mb=N]\n"
    "                        [--port_file=PATH] [--allow_insecure_remote=false]\n";

int Fail(const std::string& message, int code) {
  std::fprintf(stderr, "don_robot_bridge: %s\n%s", message.c_str(), code == 2 ? kUsage : "");
  return code;
}

}  // namespace

int main(int argc, char** argv) {
  const std::map<std::string, std::string> defaults = {
      {"address", "127.0.0.1:50061"}, {"camera_scale", "1"},    {"seed", "1"},
      {"objects", ""},                {"deformation", "0"},     {"max_message_mb", "64"},
      {"port_file", ""},              {"allow_insecure_remote", "false"}};
  std::map<std::string, std::string> flags = defaults;
  for (int i = 1; i < argc; ++i) {
    std::string arg = argv[i];
    if (arg == "--help" || arg == "-h") {
      std::fputs(kUsage, stdout);
      return 0;
    }
    if (arg.rfind("--", 0) != 0) return Fail(absl::StrCat("unexpected argument ", arg), 2);
    arg = arg.substr(2);
    std::string value;
    const size_t equals = arg.find('=');
    if (equals != std::string::npos) {
      value = arg.substr(equals + 1);
      arg = arg.substr(0, equals);
    } else if (i + 1 < argc) {
      value = argv[++i];
    } else {
      return Fail(absl::StrCat("--", arg, " needs a value"), 2);
    }
    if (defaults.count(arg) == 0) return Fail(absl::StrCat("unknown flag --", arg), 2);
    flags[arg] = value;
  }

  // The RobotBridge protocol has no token or TLS: a non-loopback address is refused unless the
  // operator says the network is trusted. Parsed strictly (gRPC's parser would take a port of
  // 99999 modulo 65536).
  absl::StatusOr<don::server::ListenAddress> address =
      don::server::ParseListenAddress(flags["address"], "--address");
  if (!address.ok()) return Fail(std::string(address.status().message()), 2);
  const std::string& insecure = flags["allow_insecure_remote"];
  if (insecure != "true" && insecure != "false") {
    return Fail("--allow_insecure_remote must be true or false", 2);
  }
  if (!address->loopback && insecure != "true") {
    return Fail(absl::StrCat("--address=", flags["address"],
                             " is not a loopback address and the bridge has no token or TLS: "
                             "any host that reaches it can move the robot; pass "
                             "--allow_insecure_remote=true on a trusted network"),
                2);
  }

  don::server::SimRobotBackendOptions sim_options;
  if (!absl::SimpleAtod(flags["camera_scale"], &sim_options.camera_scale) ||
      !(sim_options.camera_scale > 0 && sim_options.camera_scale <= 1)) {
    return Fail("--camera_scale must be a number in (0, 1]", 2);
  }
  if (!absl::SimpleAtoi(flags["seed"], &sim_options.seed)) {
    return Fail("--seed must be a non-negative integer", 2);
  }
  if (!absl::SimpleAtod(flags["deformation"], &sim_options.deformation) ||
      !(sim_options.deformation >= 0 && sim_options.deformation <= 1)) {
    return Fail("--deformation must be a number in [0, 1]", 2);
  }
  if (!flags["objects"].empty()) {
    std::vector<std::string> objects = absl::StrSplit(flags["objects"], ',', absl::SkipEmpty());
    sim_options.objects = std::move(objects);
  }
  int max_message_mb = 0;
  if (!absl::SimpleAtoi(flags["max_message_mb"], &max_message_mb) || max_message_mb < 4 ||
      max_message_mb > 1024) {
    return Fail("--max_message_mb must be an integer in [4, 1024]", 2);
  }

  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGTERM);
  sigaddset(&signals, SIGINT);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);

  absl::StatusOr<don::sim::ObjectLibrary> library = don::sim::ObjectLibrary::Create();
  if (!library.ok()) return Fail(library.status().ToString(), 1);
  absl::StatusOr<std::unique_ptr<don::robot::SimRobot>> robot =
      don::server::MakeSimRobot(sim_options, &*library);
  if (!robot.ok()) {
    return Fail(robot.status().ToString(),
                robot.status().code() == absl::StatusCode::kInvalidArgument ? 2 : 1);
  }
  don::server::RobotBridgeServiceImpl service(robot->get(), "sim",
                                              (*robot)->world().workspace_centre_W());
  grpc::ServerBuilder builder;
  int port = 0;
  builder.AddListeningPort(flags["address"], grpc::InsecureServerCredentials(), &port);
  // A second bridge on the same port must fail, not share its connections.
  builder.AddChannelArgument(GRPC_ARG_ALLOW_REUSEPORT, 0);
  builder.SetMaxReceiveMessageSize(max_message_mb << 20);
  builder.SetMaxSendMessageSize(max_message_mb << 20);
  builder.RegisterService(&service);
  std::unique_ptr<grpc::Server> server = builder.BuildAndStart();
  if (!server || port == 0) return Fail(absl::StrCat("cannot listen on ", flags["address"]), 1);
  if (!flags["port_file"].empty()) {
    const std::string path = flags["port_file"], temp = path + ".tmp";
    {
      std::ofstream out(temp);
      out << port << "\n";
    }
    std::rename(temp.c_str(), path.c_str());
  }
  don::server::LogEvent("robot_bridge_started",
                        {{"address", flags["address"]},
                         {"port", absl::StrCat(port)},
                         {"camera", (*robot)->camera().DebugString()},
                         {"objects", flags["objects"]}});
  int signal_number = 0;
  sigwait(&signals, &signal_number);
  don::server::LogEvent("signal", {{"signal", signal_number == SIGTERM ? "SIGTERM" : "SIGINT"}});
  (*robot)->EStop();  // leave the arm stopped
  server->Shutdown(std::chrono::system_clock::now() + std::chrono::milliseconds(500));
  return 0;
}
