#include "server/robot_backend.h"

#include <optional>
#include <random>

#include "absl/strings/escaping.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/common/status_macros.h"
#include "core/sim/world.h"
#include "server/resource_names.h"

namespace don::server {

absl::StatusOr<RobotBackendSpec> ParseRobotBackend(const std::string& value) {
  RobotBackendSpec spec;
  if (value == "sim") return spec;
  constexpr char kBridge[] = "bridge:";
  const std::string usage = "available: sim, bridge:HOST:PORT";
  if (value.rfind(kBridge, 0) != 0) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "--robot=%s is not a known backend (%s)", absl::CHexEscape(value), usage));
  }
  const std::string address = value.substr(sizeof(kBridge) - 1);
  const size_t colon = address.rfind(':');
  const std::optional<int64_t> port =
      colon == std::string::npos ? std::nullopt : ParseDecimal(address.substr(colon + 1), 5);
  if (colon == 0 || !port || *port < 1 || *port > 65535) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "--robot=%s: the bridge address must be HOST:PORT with a port in 1..65535 (%s)",
        absl::CHexEscape(value), usage));
  }
  spec.kind = RobotBackendSpec::Kind::kBridge;
  spec.bridge_address = address;
  return spec;
}

absl::StatusOr<std::unique_ptr<robot::SimRobot>> MakeSimRobot(
    const SimRobotBackendOptions& options, const sim::ObjectLibrary* library) {
  if (!(options.camera_scale > 0.0 && options.camera_scale <= 1.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("camera_scale is ", options.camera_scale, "; it must be in (0, 1]"));
  }
  if (!(options.deformation >= 0.0 && options.deformation <= 1.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("deformation is ", options.deformation, "; it must be in [0, 1]"));
  }
  DON_ASSIGN_OR_RETURN(std::unique_ptr<sim::SimWorld> world, sim::SimWorld::Create());
  if (!options.objects.empty()) {
    DON_CHECK(library != nullptr);
    std::vector<std::shared_ptr<const sim::ObjectModel>> models;
    for (const std::string& name : options.objects) {
      absl::StatusOr<std::shared_ptr<const sim::ObjectModel>> model = library->Load(name);
      if (!model.ok()) {
        return absl::InvalidArgumentError(absl::StrFormat(
            "objects: \"%s\" cannot be placed: %s", absl::CHexEscape(name),
            model.status().message()));
      }
      models.push_back(*model);
    }
    std::mt19937 rng(options.seed);
    DON_RETURN_IF_ERROR(world->PlaceRandomly(models, options.deformation, &rng));
  }
  DON_RETURN_IF_ERROR(world->Commit());  // renderable before anything is placed or captured
  robot::SimRobotOptions robot_options;
  robot_options.seed = options.seed;
  robot_options.true_X_EC = options.true_X_EC;
  if (options.camera_scale != 1.0) {
    robot_options.camera = robot_options.camera.Scaled(options.camera_scale);
  }
  return robot::SimRobot::Create(std::move(world), robot_options);
}

}  // namespace don::server
