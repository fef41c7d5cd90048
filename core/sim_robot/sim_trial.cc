#include "core/sim_robot/sim_trial.h"

#include <algorithm>
#include <random>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "core/common/status_macros.h"
#include "core/sim/deformation.h"
#include "core/sim/ground_truth.h"
#include "core/sim/keypoint_projection.h"
#include "core/sim/keypoints.h"
#include "core/sim/world.h"
#include "yaml-cpp/yaml.h"

namespace don::grasp {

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
    return absl::FailedPreconditionError(
        absl::StrFormat("pixel (%d, %d) is outside the %dx%d ground truth of frame %d", u, v,
                        truth->instance.cols, truth->instance.rows, index));
  }
  ClickedPoint point;
  point.instance_id = truth->instance.at<uint16_t>(v, u);
  if (point.instance_id == 0) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "pixel (%d, %d) of frame %d shows no object (simulator ground truth), so there is no "
        "point to track into a new configuration",
        u, v, index));
  }
  const cv::Vec3f s = truth->surface_O.at<cv::Vec3f>(v, u);
  point.p_O = Eigen::Vector3f(s[0], s[1], s[2]);
  try {
    const YAML::Node world = YAML::LoadFile(world_path.string());
    for (const YAML::Node& object : world["objects"]) {
      if (object["instance_id"].as<int>() == point.instance_id) {
        point.object_name = object["name"].as<std::string>();
      }
    }
  } catch (const YAML::Exception& e) {
    return absl::DataLossError(absl::StrCat(world_path.string(), ": ", e.what()));
  }
  if (point.object_name.empty()) {
    return absl::DataLossError(absl::StrFormat("%s lists no object with instance id %d",
                                               world_path.string(), point.instance_id));
  }
  return point;
}

absl::StatusOr<KeypointClick> ReferenceKeypointPixel(const std::filesystem::path& scene_dir,
                                                     int index, const std::string& name,
                                                     const sim::ObjectLibrary& library) {
  DON_ASSIGN_OR_RETURN(sim::SceneKeypoints scene_keypoints,
                       sim::SceneKeypoints::Open(scene_dir, library));
  DON_ASSIGN_OR_RETURN(std::vector<sim::KeypointObservation> observations,
                       scene_keypoints.Observe(index));
  std::vector<std::string> valid;
  const sim::KeypointObservation* chosen = nullptr;
  bool named = false;
  for (const auto& o : observations) {
    if (std::find(valid.begin(), valid.end(), o.keypoint.name) == valid.end()) {
      valid.push_back(o.keypoint.name);
    }
    if (o.keypoint.name != name) continue;
    named = true;
    if (o.visible && chosen == nullptr) chosen = &o;
  }
  if (!named) {
    return absl::InvalidArgumentError(absl::StrCat(
        "no object of ", scene_dir.string(), " has a keypoint '", name, "'; valid names there: ",
        valid.empty() ? "none (objects with keypoints: " +
                            absl::StrJoin(sim::ObjectsWithKeypoints(), ", ") + ")"
                      : absl::StrJoin(valid, ", ")));
  }
  if (chosen == nullptr) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "'%s' is not visible in frame %d of %s (hidden or out of view); pick another frame", name,
        index, scene_dir.string()));
  }
  return KeypointClick{chosen->keypoint.object, chosen->pixel.x, chosen->pixel.y};
}

absl::StatusOr<std::vector<TrialObject>> TrialTargets(
    const sim::ObjectLibrary& library, const ClickedPoint& clicked,
    const std::string& reference_keypoint, const std::vector<std::string>& trial_objects) {
  std::vector<TrialObject> targets;
  if (trial_objects.empty()) {
    DON_ASSIGN_OR_RETURN(auto model, library.Load(clicked.object_name));
    Eigen::Vector3f p_O = clicked.p_O;
    if (!reference_keypoint.empty()) {
      DON_ASSIGN_OR_RETURN(auto keypoints, sim::ComputeKeypoints(*model));
      DON_ASSIGN_OR_RETURN(auto keypoint,
                           sim::FindKeypoint(keypoints, clicked.object_name, reference_keypoint));
      p_O = keypoint.p_O;
    }
    targets.push_back({model, p_O});
  }
  for (const std::string& name : trial_objects) {
    if (reference_keypoint.empty()) {
      return absl::InvalidArgumentError(
          "trial objects need a reference keypoint: on another instance, the target is the "
          "same-named keypoint");
    }
    DON_ASSIGN_OR_RETURN(auto model, library.Load(name));
    if (!sim::HasKeypoints(name)) {
      return absl::InvalidArgumentError(
          absl::StrCat("'", name, "' has no keypoints (objects with them: ",
                       absl::StrJoin(sim::ObjectsWithKeypoints(), ", "), ")"));
    }
    DON_ASSIGN_OR_RETURN(auto keypoints, sim::ComputeKeypoints(*model));
    absl::StatusOr<sim::ObjectKeypoint> keypoint =
        sim::FindKeypoint(keypoints, name, reference_keypoint);
    if (!keypoint.ok()) return absl::InvalidArgumentError(keypoint.status().message());
    targets.push_back({model, keypoint->p_O});
  }
  return targets;
}

absl::Status ValidateTrialSetup(const TrialSetup& setup) {
  if (!(setup.deformation >= 0.0 && setup.deformation <= 1.0)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("deformation is %g; it must be in [0, 1]", setup.deformation));
  }
  for (const auto& distractor : setup.distractors) {
    DON_CHECK(distractor != nullptr);
    if (setup.target && distractor->name == setup.target->model->name) {
      return absl::InvalidArgumentError(
          absl::StrCat("distractors lists the target object '", distractor->name, "' itself"));
    }
  }
  return absl::OkStatus();
}

absl::StatusOr<TrialArrangement> ArrangeTrial(robot::SimRobot& robot, const TrialSetup& setup) {
  DON_RETURN_IF_ERROR(ValidateTrialSetup(setup));
  std::mt19937 rng(setup.seed);
  sim::SimWorld& world = robot.world();
  std::vector<std::shared_ptr<const sim::ObjectModel>> placed_models = setup.distractors;
  if (setup.target) placed_models.insert(placed_models.begin(), setup.target->model);
  if (placed_models.empty()) {
    world.ClearObjects();
  } else {
    // Several large objects may not fit at the first random draw: draw again (seeded).
    absl::Status placed = absl::OkStatus();
    for (int attempt = 0; attempt < 50; ++attempt) {
      placed = world.PlaceRandomly(placed_models, setup.deformation, &rng);
      if (placed.ok()) break;
    }
    DON_RETURN_IF_ERROR(placed);
  }
  world.set_lighting(sim::SimWorld::RandomLighting(&rng));
  // The sensor noise from the trial's seed too (decorrelated from the placement's draws).
  robot.ReseedNoise(setup.seed * 7919u + 1u);
  DON_RETURN_IF_ERROR(world.Commit());

  TrialArrangement arrangement;
  arrangement.truth.present = setup.target.has_value();
  arrangement.description = "no target";
  if (!setup.target) return arrangement;
  const TrialObject& target = *setup.target;
  arrangement.truth.object_name = target.model->name;
  for (const sim::PlacedObject& placed : world.objects()) {
    if (placed.model != target.model) continue;
    arrangement.target_instance = placed.instance_id;
    arrangement.description =
        absl::StrCat(target.model->name, " (", placed.deformation.DebugString(), ")");
    arrangement.truth.p_W_true =
        (placed.X_WO.cast<float>() *
         sim::Deform({target.p_O}, target.model->mesh.Bounds(), placed.deformation)[0])
            .cast<double>();
  }
  DON_CHECK(arrangement.target_instance >= 0);  // PlaceRandomly placed every model
  for (size_t i = 0; i < setup.distractors.size(); ++i) {
    absl::StrAppend(&arrangement.description, i == 0 ? ", with " : ", ",
                    setup.distractors[i]->name);
  }
  return arrangement;
}

absl::StatusOr<GraspTrialResult> RunGraspTrial(robot::SimRobot& robot,
                                               const GraspPipeline& pipeline,
                                               const Matcher& matcher, const TrialSetup& setup) {
  GraspTrialResult result;
  DON_ASSIGN_OR_RETURN(result.arrangement, ArrangeTrial(robot, setup));
  DON_ASSIGN_OR_RETURN(result.outcome, pipeline.Run(robot, matcher));
  result.score = ScoreTrial(result.arrangement.truth, result.outcome);
  return result;
}

}  // namespace don::grasp
