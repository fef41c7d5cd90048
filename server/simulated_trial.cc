#include "server/simulated_trial.h"

#include <algorithm>
#include <random>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/common/status_macros.h"
#include "core/sim/deformation.h"
#include "core/sim/ground_truth.h"
#include "core/sim/world.h"
#include "yaml-cpp/yaml.h"

namespace don::server {

absl::StatusOr<ClickedPoint> ClickedPointFromGroundTruth(const std::filesystem::path& scene_dir,
                                                         int index, int u, int v) {
  const std::filesystem::path truth_dir = scene_dir / "ground_truth";
  const std::filesystem::path world_path = truth_dir / "world.yaml";
  std::error_code error;
  if (!std::filesystem::exists(world_path, error)) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "the scene has no simulator ground truth (%s is missing): a simulated trial needs a "
        "reference picked in a scene collected by the simulated robot",
        world_path.string()));
  }
  absl::StatusOr<sim::GroundTruthFrame> truth = sim::ReadGroundTruthFrame(truth_dir, index);
  if (!truth.ok()) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "no simulator ground truth for frame %d: %s", index, truth.status().message()));
  }
  if (u < 0 || v < 0 || u >= truth->instance.cols || v >= truth->instance.rows) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "pixel (%d, %d) is outside the %dx%d ground truth of frame %d", u, v,
        truth->instance.cols, truth->instance.rows, index));
  }
  const int instance = truth->instance.at<uint16_t>(v, u);
  if (instance == 0) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "pixel (%d, %d) of frame %d shows no object (simulator ground truth), so there is no "
        "point to track into a new configuration",
        u, v, index));
  }
  ClickedPoint point;
  const cv::Vec3f s = truth->surface_O.at<cv::Vec3f>(v, u);
  point.p_O = Eigen::Vector3f(s[0], s[1], s[2]);
  try {
    const YAML::Node world = YAML::LoadFile(world_path.string());
    for (const YAML::Node& object : world["objects"]) {
      if (object["instance_id"].as<int>() == instance) {
        point.object_name = object["name"].as<std::string>();
      }
    }
  } catch (const YAML::Exception& e) {
    return absl::DataLossError(absl::StrCat(world_path.string(), ": ", e.what()));
  }
  if (point.object_name.empty()) {
    return absl::DataLossError(absl::StrFormat("%s lists no object with instance id %d",
                                               world_path.string(), instance));
  }
  return point;
}

absl::StatusOr<SimulatedArrangement> SimulatedTrials::Arrange(robot::SimRobot& robot,
                                                              const ClickedPoint& point,
                                                              uint32_t seed, double deformation) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (!library_) {
    DON_ASSIGN_OR_RETURN(sim::ObjectLibrary library, sim::ObjectLibrary::Create());
    library_.emplace(std::move(library));
  }
  DON_ASSIGN_OR_RETURN(const std::shared_ptr<const sim::ObjectModel> model,
                       library_->Load(point.object_name));
  std::mt19937 rng(seed);
  sim::SimWorld& world = robot.world();
  DON_RETURN_IF_ERROR(world.PlaceRandomly({model}, deformation, &rng));
  world.set_lighting(sim::SimWorld::RandomLighting(&rng));
  DON_RETURN_IF_ERROR(world.Commit());
  DON_CHECK(world.objects().size() == 1);  // PlaceRandomly replaced the objects with one
  const sim::PlacedObject& placed = world.objects().front();
  SimulatedArrangement arrangement;
  arrangement.object = absl::StrCat(model->name, " (", placed.deformation.DebugString(), ")");
  arrangement.p_W_true =
      (placed.X_WO.cast<float>() *
       sim::Deform({point.p_O}, model->mesh.Bounds(), placed.deformation)[0])
          .cast<double>();
  return arrangement;
}

SimulatedTrialScore ScoreSimulatedTrial(const Eigen::Vector3d& p_W_true,
                                        const std::optional<Eigen::Vector3d>& p_W_located,
                                        bool executed, const geometry::RigidTransform& X_WG,
                                        const robot::GraspOutcome& grasp,
                                        double success_radius_m) {
  SimulatedTrialScore score;
  if (p_W_located) score.point_error_m = (*p_W_located - p_W_true).norm();
  if (executed && grasp.contact) {
    score.grasp_error_m = robot::DistanceToGraspedSegment(grasp, X_WG.linear().col(1), p_W_true);
    score.success = grasp.held && *score.grasp_error_m <= success_radius_m;
  }
  return score;
}

}  // namespace don::server
