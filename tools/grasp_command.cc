// `don grasp`: the user's click -> a grasp in new scenes, on the simulated robot (paper §5.4).
//
// A reference pixel in a frame of a collected scene defines the point. For each trial the
// object is placed, deformed and relit anew; the robot visits a few viewpoints, the model finds
// the best match in each, the views are triangulated, a grasp is planned on the fused cloud
// and executed. Success is scored with simulator ground truth (evaluation only): the grasp
// holds, on the target object, and the grasp closes within 2 cm of the true location of the
// clicked point (distance from the point to the segment between the two finger contacts).
// --distractors places other objects with the target in every trial (clutter, e.g. other
// instances of its class); --absent-trials N adds N trials without the target, scored by
// whether the pipeline correctly reports that there is no match.
//
// Scenario (ii), a class-general point on other instances: --reference-keypoint NAME takes the
// reference pixel from the ground-truth projection of the object's keypoint NAME (e.g. "heel",
// core/sim/keypoints.h) in the reference frame, and --trial-objects A[,B...] places a DIFFERENT
// instance of the class in each trial (A, B, A, ...); the target is then that instance's
// same-named keypoint (held, and the keypoint within 2 cm of the segment between the finger
// contacts). The RESULT line counts the trials where a point was located (grasped or not) and
// gives their median 3D error.
// --out DIR writes the reference and every view with its match marked (PNG), and each trial's
// fused cloud with the true target, the located point and the planned contacts marked (PLY).
// --look-closer 1 takes a second, closer view of the located point before planning
// (grasp::LookCloserOptions; its line "closer:" gives the close view's point and its error).
// --crop-cloud 0 fuses the whole scene for the planner instead of only the part it uses (the
// same plans, slower; --out's clouds then show the whole scene). --planner-threads N (default 2)
// runs the planner's smoothing and normals on N threads (the same plans).
// --max-attempts N retries other candidates of the plan when a grasp does not hold
// (GraspPipelineOptions::max_attempts): "successes" then counts the trials' last attempts,
// "first_attempt_successes" their first, as without retries. --retry-rescan 1 searches and
// plans again before each retry (GraspPipelineOptions::retry_rescan); "rescans" counts them.
// --oracle-matches 1 (a diagnostic, simulator ground truth) replaces the model's match in every
// view by the target's true pixel: what triangulation, planning and the grasp make of perfect
// matches.
// Each trial's sensor noise is seeded by --seed and the trial's number alone, so settings that
// capture different numbers of frames are compared on the same noise, trial for trial.

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <random>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "core/common/status_macros.h"
#include "core/grasp/grasp_pipeline.h"
#include "core/model/best_match.h"
#include "core/model/descriptor_model.h"
#include "core/robot/sim_robot.h"
#include "core/scene/ply_io.h"
#include "core/scene/scene_log.h"
#include "core/sim/ground_truth.h"
#include "core/sim/keypoint_projection.h"
#include "core/sim/keypoints.h"
#include "core/sim/object_library.h"
#include "core/sim/surface_lookup.h"
#include "opencv2/imgproc.hpp"
#include "tools/commands.h"
#include "tools/flags.h"
#include "yaml-cpp/yaml.h"

namespace don::tools {
namespace fs = std::filesystem;
namespace {

struct ModelInfo {
  int image_width = 320;
  double match_threshold = 0;
};

ModelInfo ReadModelInfo(const fs::path& model_path) {
  ModelInfo info;
  try {
    const YAML::Node config = YAML::LoadFile((model_path.parent_path() / "config.yaml").string());
    if (config["image_width"]) info.image_width = config["image_width"].as<int>();
    const YAML::Node stats =
        YAML::LoadFile((model_path.parent_path() / "descriptor_stats.yaml").string());
    if (stats["match_threshold"]) info.match_threshold = stats["match_threshold"].as<double>();
  } catch (const YAML::Exception&) {
  }
  return info;
}

// Descriptors of an RGB image at the model's resolution.
absl::StatusOr<cv::Mat> Describe(const model::DescriptorModel& model, const cv::Mat& rgb, int width) {
  cv::Mat small;
  cv::resize(rgb, small, cv::Size(width, rgb.rows * width / rgb.cols), 0, 0, cv::INTER_AREA);
  return model.Compute(small);
}

absl::Status Grasp(const Flags& flags) {
  const fs::path model_path = flags.String("model");
  const fs::path reference_scene = flags.String("reference-scene");
  if (model_path.empty() || reference_scene.empty()) {
    return absl::InvalidArgumentError("--model FILE and --reference-scene DIR are required");
  }
  DON_ASSIGN_OR_RETURN(const int reference_frame, flags.Int("reference-frame", 0, 0, 1 << 30));
  const std::vector<std::string> pixel = absl::StrSplit(flags.String("pixel"), ',');
  int u = -1, v = -1;
  const std::string reference_keypoint = flags.String("reference-keypoint");
  const std::vector<std::string> trial_objects = flags.List("trial-objects");
  if (flags.Has("reference-keypoint") && reference_keypoint.empty()) {
    return absl::InvalidArgumentError("--reference-keypoint needs a keypoint name, e.g. heel");
  }
  if (!reference_keypoint.empty() && flags.Has("pixel")) {
    return absl::InvalidArgumentError("give either --pixel or --reference-keypoint, not both");
  }
  if (!trial_objects.empty() && reference_keypoint.empty()) {
    return absl::InvalidArgumentError(
        "--trial-objects needs --reference-keypoint NAME: on another instance, the target is "
        "the same-named keypoint");
  }
  const bool centre_of_mask = flags.String("pixel") == "mask-centre";
  if (reference_keypoint.empty() && !centre_of_mask &&
      (pixel.size() != 2 || !absl::SimpleAtoi(pixel[0], &u) || !absl::SimpleAtoi(pixel[1], &v))) {
    return absl::InvalidArgumentError(
        "--pixel U,V (reference pixel, full resolution), --pixel mask-centre or "
        "--reference-keypoint NAME is required");
  }
  DON_ASSIGN_OR_RETURN(const int trials, flags.Int("trials", 5, 1, 1000));
  DON_ASSIGN_OR_RETURN(const double deformation, flags.Double("deformation", 0.6, 0.0, 1.0));
  DON_ASSIGN_OR_RETURN(const int seed, flags.Int("seed", 100, 0, 1 << 30));
  const fs::path out = flags.String("out", "");

  DON_ASSIGN_OR_RETURN(scene::SceneLog log, scene::SceneLog::Open(reference_scene));
  DON_ASSIGN_OR_RETURN(cv::Mat reference_rgb, log.ReadRgb(reference_frame));
  DON_ASSIGN_OR_RETURN(sim::ObjectLibrary library, sim::ObjectLibrary::Create());
  if (!reference_keypoint.empty()) {
    // The keypoint's ground-truth projection in the reference frame (evaluation-only truth,
    // standing in for a user who clicks the heel).
    DON_ASSIGN_OR_RETURN(sim::SceneKeypoints scene_keypoints,
                         sim::SceneKeypoints::Open(reference_scene, library));
    DON_ASSIGN_OR_RETURN(std::vector<sim::KeypointObservation> observations,
                         scene_keypoints.Observe(reference_frame));
    std::vector<std::string> valid;
    const sim::KeypointObservation* chosen = nullptr;
    bool named = false;
    for (const auto& o : observations) {
      if (std::find(valid.begin(), valid.end(), o.keypoint.name) == valid.end()) {
        valid.push_back(o.keypoint.name);
      }
      if (o.keypoint.name != reference_keypoint) continue;
      named = true;
      if (o.visible && chosen == nullptr) chosen = &o;
    }
    if (!named) {
      return absl::InvalidArgumentError(absl::StrCat(
          "--reference-keypoint: no object of ", reference_scene.string(), " has a keypoint '",
          reference_keypoint, "'; valid names there: ",
          valid.empty() ? "none (objects with keypoints: " +
                              absl::StrJoin(sim::ObjectsWithKeypoints(), ", ") + ")"
                        : absl::StrJoin(valid, ", ")));
    }
    if (chosen == nullptr) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "--reference-keypoint: '%s' is not visible in frame %d of %s (hidden or out of view); "
          "pick another frame",
          reference_keypoint, reference_frame, reference_scene.string()));
    }
    u = chosen->pixel.x;
    v = chosen->pixel.y;
    std::printf("reference keypoint '%s' of %s at pixel (%d, %d) of frame %d\n",
                reference_keypoint.c_str(), chosen->keypoint.object.c_str(), u, v,
                reference_frame);
  }
  if (centre_of_mask) {
    // The object pixel nearest the centre of the frame's object mask (from change detection).
    DON_ASSIGN_OR_RETURN(cv::Mat mask, log.ReadMask(reference_frame));
    const cv::Moments moments = cv::moments(mask, true);
    if (moments.m00 < 1) return absl::FailedPreconditionError("the reference frame's mask is empty");
    const cv::Point2d centre(moments.m10 / moments.m00, moments.m01 / moments.m00);
    double best = 1e18;
    for (int r = 0; r < mask.rows; ++r)
      for (int c = 0; c < mask.cols; ++c)
        if (mask.at<uint8_t>(r, c) && cv::norm(cv::Point2d(c, r) - centre) < best) {
          best = cv::norm(cv::Point2d(c, r) - centre);
          u = c;
          v = r;
        }
  }
  if (u < 0 || v < 0 || u >= reference_rgb.cols || v >= reference_rgb.rows) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "pixel (%d, %d) outside the %dx%d reference image", u, v, reference_rgb.cols,
        reference_rgb.rows));
  }
  // The model is loaded once the reference is known to be valid.
  DON_ASSIGN_OR_RETURN(auto model, model::DescriptorModel::Load(model_path.string()));
  ModelInfo info = ReadModelInfo(model_path);
  DON_ASSIGN_OR_RETURN(info.match_threshold,
                       flags.Double("threshold", info.match_threshold * 1.5, 0.0, 1e6));
  const double scale = static_cast<double>(info.image_width) / reference_rgb.cols;
  DON_ASSIGN_OR_RETURN(cv::Mat reference_descriptors,
                       Describe(*model, reference_rgb, info.image_width));
  // Sub-pixel, as GraspPoint: the reference descriptor interpolated at the clicked pixel's
  // centre, each view's best match refined by a parabola (model/best_match.h).
  DON_ASSIGN_OR_RETURN(std::vector<float> reference,
                       model::DescriptorAtFullResolutionPixel(reference_descriptors, u, v, scale));

  // Ground truth of the clicked point (evaluation only): the undeformed surface point it sees.
  DON_ASSIGN_OR_RETURN(sim::GroundTruthFrame truth,
                       sim::ReadGroundTruthFrame(log.ground_truth_dir(), reference_frame));
  if (truth.instance.at<uint16_t>(v, u) == 0) {
    return absl::InvalidArgumentError(
        absl::StrFormat("pixel (%d, %d) of the reference frame is not on an object", u, v));
  }
  const cv::Vec3f s = truth.surface_O.at<cv::Vec3f>(v, u);
  const Eigen::Vector3f p_O(s[0], s[1], s[2]);
  const YAML::Node world_yaml = YAML::LoadFile((log.ground_truth_dir() / "world.yaml").string());
  std::string object_name;
  for (const auto& object : world_yaml["objects"]) {
    if (object["instance_id"].as<int>() == truth.instance.at<uint16_t>(v, u))
      object_name = object["name"].as<std::string>();
  }
  DON_ASSIGN_OR_RETURN(auto reference_model, library.Load(object_name));
  // What each trial places and aims at: the reference object and the clicked surface point, or
  // with --trial-objects another instance and its same-named keypoint.
  struct TrialTarget {
    std::shared_ptr<const sim::ObjectModel> model;
    Eigen::Vector3f p_O;
  };
  std::vector<TrialTarget> targets;
  if (trial_objects.empty()) {
    Eigen::Vector3f target_O = p_O;
    if (!reference_keypoint.empty()) {
      DON_ASSIGN_OR_RETURN(auto keypoints, sim::ComputeKeypoints(*reference_model));
      DON_ASSIGN_OR_RETURN(auto keypoint,
                           sim::FindKeypoint(keypoints, object_name, reference_keypoint));
      target_O = keypoint.p_O;
    }
    targets.push_back({reference_model, target_O});
  }
  for (const std::string& name : trial_objects) {
    DON_ASSIGN_OR_RETURN(auto trial_model, library.Load(name));
    if (!sim::HasKeypoints(name)) {
      return absl::InvalidArgumentError(
          absl::StrCat("--trial-objects: '", name, "' has no keypoints (objects with them: ",
                       absl::StrJoin(sim::ObjectsWithKeypoints(), ", "), ")"));
    }
    DON_ASSIGN_OR_RETURN(auto keypoints, sim::ComputeKeypoints(*trial_model));
    absl::StatusOr<sim::ObjectKeypoint> keypoint =
        sim::FindKeypoint(keypoints, name, reference_keypoint);
    if (!keypoint.ok()) {
      return absl::InvalidArgumentError(
          absl::StrCat("--trial-objects: ", keypoint.status().message()));
    }
    targets.push_back({trial_model, keypoint->p_O});
  }
  // Clutter: other objects placed with the target in every trial (e.g. other instances of its
  // class), and trials without the target, where the right answer is NO_MATCH.
  std::vector<std::shared_ptr<const sim::ObjectModel>> distractors;
  for (const std::string& name : flags.List("distractors")) {
    for (const TrialTarget& target : targets) {
      if (name == target.model->name) {
        return absl::InvalidArgumentError(absl::StrCat(
            "--distractors lists the target object '", name, "' itself"));
      }
    }
    DON_ASSIGN_OR_RETURN(auto distractor, library.Load(name));
    distractors.push_back(distractor);
  }
  DON_ASSIGN_OR_RETURN(const int absent_trials, flags.Int("absent-trials", 0, 0, 1000));
  DON_ASSIGN_OR_RETURN(const int min_views, flags.Int("min-views", 2, 1, 16));
  grasp::GraspPipelineOptions defaults;
  DON_ASSIGN_OR_RETURN(const double max_reprojection_px,
                       flags.Double("max-reprojection-px",
                                    defaults.triangulation.max_reprojection_px, 0.5, 1000.0));
  DON_ASSIGN_OR_RETURN(const double search_min_height_mm,
                       flags.Double("search-min-height-mm", defaults.search_min_height_m * 1e3,
                                    0.0, 1000.0));
  // Multi-view voting (core/grasp/multi_view_vote.h): 1 on (the default), 0 off.
  DON_ASSIGN_OR_RETURN(const int vote, flags.Int("vote", defaults.vote.enabled ? 1 : 0, 0, 1));
  DON_ASSIGN_OR_RETURN(const int vote_candidates,
                       flags.Int("vote-candidates", defaults.vote.candidates_per_view, 1, 100));
  DON_ASSIGN_OR_RETURN(const double vote_radius_px,
                       flags.Double("vote-radius-px", defaults.vote.search_radius_px, 0.0, 200.0));
  DON_ASSIGN_OR_RETURN(const int vote_back_faces,
                       flags.Int("vote-skip-back-faces", defaults.vote.skip_back_faces ? 1 : 0,
                                 0, 1));
  DON_ASSIGN_OR_RETURN(const int vote_mean,
                       flags.Int("vote-mean-score", defaults.vote.mean_score ? 1 : 0, 0, 1));
  const grasp::GraspPlannerOptions planner_defaults;
  DON_ASSIGN_OR_RETURN(const double sample_radius_mm,
                       flags.Double("sample-radius-mm", planner_defaults.sample_radius_m * 1e3,
                                    1.0, 200.0));
  DON_ASSIGN_OR_RETURN(const double target_distance_scale_mm,
                       flags.Double("target-distance-scale-mm",
                                    planner_defaults.target_distance_scale_m * 1e3, 0.1, 1000.0));
  DON_ASSIGN_OR_RETURN(const double approach_weight,
                       flags.Double("approach-weight", planner_defaults.approach_weight, 0.0, 100.0));
  DON_ASSIGN_OR_RETURN(const int views, flags.Int("views", 4, 1, 16));
  const grasp::LookCloserOptions closer_defaults;
  DON_ASSIGN_OR_RETURN(const int look_closer,
                       flags.Int("look-closer", closer_defaults.enabled ? 1 : 0, 0, 1));
  DON_ASSIGN_OR_RETURN(const double look_closer_distance_mm,
                       flags.Double("look-closer-distance-mm", closer_defaults.distance_m * 1e3,
                                    150.0, 1000.0));
  DON_ASSIGN_OR_RETURN(const double look_closer_radius_mm,
                       flags.Double("look-closer-radius-mm",
                                    closer_defaults.search_radius_m * 1e3, 1.0, 300.0));
  DON_ASSIGN_OR_RETURN(const double look_closer_elevation_deg,
                       flags.Double("look-closer-min-elevation-deg",
                                    closer_defaults.min_elevation_deg, 0.0, 90.0));
  DON_ASSIGN_OR_RETURN(const int look_closer_fuse,
                       flags.Int("look-closer-fuse", closer_defaults.fuse ? 1 : 0, 0, 1));
  DON_ASSIGN_OR_RETURN(const double look_closer_move_mm,
                       flags.Double("look-closer-max-move-mm", closer_defaults.max_move_m * 1e3,
                                    0.0, 1000.0));
  // Retry on a failed hold (GraspPipelineOptions::max_attempts).
  DON_ASSIGN_OR_RETURN(const int max_attempts,
                       flags.Int("max-attempts", defaults.max_attempts, 1, 20));
  DON_ASSIGN_OR_RETURN(const double retry_min_distance_mm,
                       flags.Double("retry-min-distance-mm", defaults.retry_min_distance_m * 1e3,
                                    0.0, 1000.0));
  DON_ASSIGN_OR_RETURN(const double retry_min_angle_deg,
                       flags.Double("retry-min-angle-deg", defaults.retry_min_angle_deg, 0.0,
                                    180.0));
  DON_ASSIGN_OR_RETURN(const int retry_rescan,
                       flags.Int("retry-rescan", defaults.retry_rescan ? 1 : 0, 0, 1));
  // Diagnostic (evaluation only): matches from simulator ground truth instead of the model.
  DON_ASSIGN_OR_RETURN(const int oracle_matches, flags.Int("oracle-matches", 0, 0, 1));
  // 0: fuse the whole scene for the planner (the baseline of bench/grasp_latency.sh).
  DON_ASSIGN_OR_RETURN(const int crop_cloud, flags.Int("crop-cloud", 1, 0, 1));
  DON_ASSIGN_OR_RETURN(const int planner_threads,
                       flags.Int("planner-threads", planner_defaults.threads, 1, 64));
  const std::string look_closer_mode = flags.String("look-closer-mode", "replace");
  if (look_closer_mode != "replace" && look_closer_mode != "mean" &&
      look_closer_mode != "locate") {
    return absl::InvalidArgumentError(absl::StrFormat(
        "--look-closer-mode '%s': expected replace, mean or locate", look_closer_mode));
  }
  DON_ASSIGN_OR_RETURN(const double collision_margin_mm,
                       flags.Double("collision-margin-mm",
                                    planner_defaults.collision_margin_m * 1e3, 0.0, 20.0));
  DON_ASSIGN_OR_RETURN(const double contact_margin_mm,
                       flags.Double("contact-margin-mm",
                                    planner_defaults.contact_margin_m * 1e3, 0.0, 20.0));
  DON_ASSIGN_OR_RETURN(const int max_samples,
                       flags.Int("max-samples", planner_defaults.max_samples, 1, 100000));
  DON_ASSIGN_OR_RETURN(const double max_unobserved_fraction,
                       flags.Double("max-unobserved-fraction",
                                    planner_defaults.max_unobserved_fraction, 0.0, 1.0));
  DON_ASSIGN_OR_RETURN(const double min_pad_support_mm,
                       flags.Double("min-pad-support-mm",
                                    planner_defaults.min_pad_support_m * 1e3, 0.0, 20.0));
  DON_ASSIGN_OR_RETURN(const double max_pad_normal_deg,
                       flags.Double("max-pad-normal-deg", planner_defaults.max_pad_normal_deg,
                                    1.0, 90.0));
  DON_ASSIGN_OR_RETURN(const double pad_compliance_mm,
                       flags.Double("pad-compliance-mm", planner_defaults.pad_compliance_m * 1e3,
                                    0.0, 20.0));
  DON_ASSIGN_OR_RETURN(const double normal_radius_mm,
                       flags.Double("normal-radius-mm", planner_defaults.normal_radius_m * 1e3,
                                    1.0, 100.0));
  DON_ASSIGN_OR_RETURN(const double smooth_radius_mm,
                       flags.Double("smooth-radius-mm", planner_defaults.smooth_radius_m * 1e3,
                                    0.0, 50.0));
  DON_ASSIGN_OR_RETURN(const double min_width_mm,
                       flags.Double("min-width-mm", planner_defaults.min_width_m * 1e3, 0.0,
                                    80.0));
  DON_ASSIGN_OR_RETURN(const double wall_thickness_mm,
                       flags.Double("wall-thickness-mm", planner_defaults.wall_thickness_m * 1e3,
                                    0.0, 20.0));
  DON_ASSIGN_OR_RETURN(const double wall_pinch_cost,
                       flags.Double("wall-pinch-cost", planner_defaults.wall_pinch_cost, 0.0,
                                    100.0));
  DON_ASSIGN_OR_RETURN(const double pre_grasp_clearance_mm,
                       flags.Double("pre-grasp-clearance-mm",
                                    planner_defaults.pre_grasp_clearance_m * 1e3, 0.0, 100.0));
  DON_ASSIGN_OR_RETURN(const double max_antipodal_deg,
                       flags.Double("max-antipodal-deg", planner_defaults.max_antipodal_deg, 1.0, 89.0));
  DON_ASSIGN_OR_RETURN(const double antipodal_scale_deg,
                       flags.Double("antipodal-scale-deg", planner_defaults.antipodal_scale_deg, 0.1, 1000.0));
  // Planner ablations: target-line seed directions (0: point seeds only) and contact depths.
  DON_ASSIGN_OR_RETURN(const int axis_directions,
                       flags.Int("axis-directions", planner_defaults.axis_directions, 0, 180));
  std::vector<double> contact_depths_m;
  for (const std::string& text : flags.List("contact-depths-mm")) {
    double depth_mm = 0;
    if (!absl::SimpleAtod(text, &depth_mm) || !(depth_mm >= 0 && depth_mm < 45)) {
      return absl::InvalidArgumentError(absl::StrCat(
          "--contact-depths-mm: '", text, "' is not a depth in mm in [0, 45), e.g. 10,0"));
    }
    contact_depths_m.push_back(depth_mm / 1000.0);
  }
  if (!out.empty()) {
    fs::create_directories(out);
    cv::Mat picture = reference_rgb.clone();
    cv::circle(picture, cv::Point(u, v), 6, cv::Scalar(0, 255, 0), 2, cv::LINE_AA);
    DON_RETURN_IF_ERROR(scene::WriteImage(out / "reference.png", picture));
  }

  DON_ASSIGN_OR_RETURN(std::unique_ptr<sim::SimWorld> world, sim::SimWorld::Create());
  robot::SimRobotOptions robot_options;
  robot_options.seed = static_cast<uint32_t>(seed);
  if (flags.Has("finger-pad-mm")) {
    // The simulated finger's contact pad, width and length in mm; 0,0 is one ray at the tip.
    const std::vector<std::string> pad = flags.List("finger-pad-mm");
    double width_mm = 0, length_mm = 0;
    if (pad.size() != 2 || !absl::SimpleAtod(pad[0], &width_mm) ||
        !absl::SimpleAtod(pad[1], &length_mm)) {
      return absl::InvalidArgumentError(
          "--finger-pad-mm needs WIDTH,LENGTH in mm (e.g. 20,20; 0,0 for one ray at the tip)");
    }
    robot_options.finger_pad_width_m = width_mm / 1000.0;
    robot_options.finger_pad_length_m = length_mm / 1000.0;
  }
  DON_ASSIGN_OR_RETURN(auto robot, robot::SimRobot::Create(std::move(world), robot_options));
  std::mt19937 rng(static_cast<uint32_t>(seed));
  int successes = 0, first_attempt_successes = 0, no_match_correct = 0, wrong_object = 0;
  int executions = 0, retried_trials = 0, rescans = 0;
  std::vector<double> errors_mm;
  for (int trial = 0; trial < trials + absent_trials; ++trial) {
    const bool present = trial < trials;
    const TrialTarget& target = targets[static_cast<size_t>(trial) % targets.size()];
    const auto& object_model = target.model;
    sim::SimWorld& w = robot->world();
    std::vector<std::shared_ptr<const sim::ObjectModel>> placed_models = distractors;
    if (present) placed_models.insert(placed_models.begin(), object_model);
    if (placed_models.empty()) {
      w.ClearObjects();
    } else {
      // Several large objects may not fit at the first random draw: draw again (seeded).
      absl::Status placed = absl::OkStatus();
      for (int attempt = 0; attempt < 50; ++attempt) {
        placed = w.PlaceRandomly(placed_models, deformation, &rng);
        if (placed.ok()) break;
      }
      DON_RETURN_IF_ERROR(placed);
    }
    w.set_lighting(sim::SimWorld::RandomLighting(&rng));
    // Each trial's sensor noise depends on the seed and the trial only, so that two settings
    // that capture different numbers of frames see the same noise in the same trial.
    robot->ReseedNoise(static_cast<uint32_t>(seed) * 7919u + static_cast<uint32_t>(trial));
    DON_RETURN_IF_ERROR(w.Commit());
    Eigen::Vector3d p_WTarget = Eigen::Vector3d::Constant(NAN);
    int target_instance = -1;
    for (const sim::PlacedObject& placed : w.objects()) {
      if (!present || placed.model != object_model) continue;
      target_instance = placed.instance_id;
      p_WTarget = (placed.X_WO.cast<float>() *
                   sim::Deform({target.p_O}, object_model->mesh.Bounds(), placed.deformation)[0])
                      .cast<double>();
    }
    grasp::GraspPipelineOptions options;
    options.match_threshold = info.match_threshold;
    options.min_agreeing_views = min_views;
    options.triangulation.max_reprojection_px = max_reprojection_px;
    options.search_min_height_m = search_min_height_mm * 1e-3;
    options.vote.enabled = vote == 1;
    options.vote.candidates_per_view = vote_candidates;
    options.vote.search_radius_px = vote_radius_px;
    options.vote.skip_back_faces = vote_back_faces == 1;
    options.vote.mean_score = vote_mean == 1;
    options.crop_cloud_to_planner = crop_cloud == 1;
    options.max_attempts = max_attempts;
    options.retry_min_distance_m = retry_min_distance_mm * 1e-3;
    options.retry_min_angle_deg = retry_min_angle_deg;
    options.retry_rescan = retry_rescan == 1;
    options.planner.threads = planner_threads;
    options.planner.max_antipodal_deg = max_antipodal_deg;
    options.planner.sample_radius_m = sample_radius_mm * 1e-3;
    options.planner.max_samples = max_samples;
    options.planner.max_unobserved_fraction = max_unobserved_fraction;
    options.planner.min_pad_support_m = min_pad_support_mm * 1e-3;
    options.planner.max_pad_normal_deg = max_pad_normal_deg;
    options.planner.pad_compliance_m = pad_compliance_mm * 1e-3;
    options.planner.collision_margin_m = collision_margin_mm * 1e-3;
    options.planner.contact_margin_m = contact_margin_mm * 1e-3;
    options.planner.normal_radius_m = normal_radius_mm * 1e-3;
    options.planner.smooth_radius_m = smooth_radius_mm * 1e-3;
    options.planner.min_width_m = min_width_mm * 1e-3;
    options.planner.wall_thickness_m = wall_thickness_mm * 1e-3;
    options.planner.wall_pinch_cost = wall_pinch_cost;
    options.planner.pre_grasp_clearance_m = pre_grasp_clearance_mm * 1e-3;
    options.planner.antipodal_scale_deg = antipodal_scale_deg;
    options.planner.axis_directions = axis_directions;
    if (!contact_depths_m.empty()) options.planner.contact_depths_m = contact_depths_m;
    options.planner.target_distance_scale_m = target_distance_scale_mm * 1e-3;
    options.planner.approach_weight = approach_weight;
    options.look_closer.enabled = look_closer == 1;
    options.look_closer.distance_m = look_closer_distance_mm * 1e-3;
    options.look_closer.search_radius_m = look_closer_radius_mm * 1e-3;
    options.look_closer.min_elevation_deg = look_closer_elevation_deg;
    options.look_closer.fuse = look_closer_fuse == 1;
    options.look_closer.max_move_m = look_closer_move_mm * 1e-3;
    options.look_closer.mode = look_closer_mode == "replace"
                                   ? grasp::LookCloserOptions::Mode::kReplace
                               : look_closer_mode == "mean" ? grasp::LookCloserOptions::Mode::kMean
                                                            : grasp::LookCloserOptions::Mode::kLocateOnly;
    const Eigen::Vector3d centre = w.workspace_centre_W() + Eigen::Vector3d(0, 0, 0.05);
    // The search views: 4 by default at these azimuths (as before --views), else evenly spaced.
    std::vector<double> azimuths = {0.0, 1.6, 3.14, 4.7};
    if (views != 4) {
      azimuths.clear();
      for (int k = 0; k < views; ++k) azimuths.push_back(2 * M_PI * k / views);
    }
    for (double azimuth : azimuths) {
      const Eigen::Vector3d eye =
          centre + 0.55 * Eigen::Vector3d(std::cos(0.9) * std::cos(azimuth + M_PI),
                                          std::cos(0.9) * std::sin(azimuth + M_PI), std::sin(0.9));
      options.viewpoints_X_WC.push_back(geometry::LookAt(eye, centre));
    }
    DON_ASSIGN_OR_RETURN(grasp::GraspPipeline pipeline, grasp::GraspPipeline::Create(options));
    int view = 0;
    // --oracle-matches: in each image the pixel of the target object whose rest-surface point is
    // nearest the target's, at "distance" 0 (the located point then shows what triangulation
    // and planning make of perfect matches); no pixel of it in view: +infinity.
    auto oracle = [&](const cv::Mat&, const cv::Mat& search_mask) {
      grasp::PixelMatch best;
      best.distance = std::numeric_limits<double>::infinity();
      if (const auto pixel = sim::NearestSurfacePixel(robot->last_ground_truth(), target_instance,
                                                      target.p_O.cast<double>(), search_mask)) {
        best.uv = pixel->uv;
        best.distance = 0;
      }
      return best;
    };
    auto matcher = [&](const cv::Mat& rgb,
                       const cv::Mat& search_mask) -> absl::StatusOr<grasp::PixelMatch> {
      if (oracle_matches == 1) return oracle(rgb, search_mask);
      const auto inference_start = std::chrono::steady_clock::now();
      DON_ASSIGN_OR_RETURN(cv::Mat descriptors, Describe(*model, rgb, info.image_width));
      const double inference_s = std::chrono::duration<double>(
                                     std::chrono::steady_clock::now() - inference_start)
                                     .count();
      DON_ASSIGN_OR_RETURN(const model::SubpixelMatch best,
                           model::FindSubpixelMatch(descriptors, reference, scale, search_mask));
      grasp::PixelMatch match;
      match.inference_s = inference_s;
      match.uv = Eigen::Vector2d(best.uv.x, best.uv.y);
      match.distance = best.distance;
      match.cost_map = best.distance_map;
      match.cost_map_scale = scale;
      if (!out.empty()) {
        cv::Mat picture = rgb.clone();
        cv::circle(picture, cv::Point(static_cast<int>(match.uv.x()), static_cast<int>(match.uv.y())),
                   6, cv::Scalar(0, 255, 0), 2, cv::LINE_AA);
        (void)scene::WriteImage(out / absl::StrFormat("trial_%02d_view_%d.png", trial, view), picture);
      }
      ++view;
      return match;
    };
    DON_ASSIGN_OR_RETURN(grasp::GraspPointOutcome outcome, pipeline.Run(*robot, matcher));
    bool success = false;
    double contact_mm = NAN, finger_mm = NAN;
    if (!present) {
      const bool correct = outcome.result == grasp::GraspPointResult::kNoMatch;
      no_match_correct += correct;
      std::printf("trial %d (target absent): %s; %s\n", trial,
                  grasp::GraspPointResultName(outcome.result),
                  correct ? "correctly no match" : "WRONG: reported a match");
      (void)robot->Reset();
      continue;
    }
    // The located point's error counts wherever a point was located: grasped or not.
    const bool located = outcome.result == grasp::GraspPointResult::kMatchFound ||
                         outcome.result == grasp::GraspPointResult::kNoGrasp;
    if (located) errors_mm.push_back((outcome.p_W - p_WTarget).norm() * 1000.0);
    // One executed grasp's score: held, on the target object, closing within 2 cm of the target.
    struct Score {
      bool success = false, wrong_object = false;
      double contact_mm = NAN, finger_mm = NAN;
    };
    const auto score = [&](const geometry::RigidTransform& X_WG,
                           const robot::GraspOutcome& grasp) {
      Score result;
      if (!grasp.contact) return result;
      const Eigen::Vector3d y_G = X_WG.linear().col(1);
      const Eigen::Vector3d mid = grasp.contact_midpoint_W;
      const double half = grasp.width_m / 2;
      result.finger_mm = 1000.0 * std::min((mid + half * y_G - p_WTarget).norm(),
                                           (mid - half * y_G - p_WTarget).norm());
      result.contact_mm = 1000.0 * robot::DistanceToGraspedSegment(grasp, y_G, p_WTarget);
      const bool right_object = grasp.object_name == object_model->name;
      result.wrong_object = grasp.held && !right_object;
      result.success = grasp.held && right_object && result.contact_mm <= 20.0;
      return result;
    };
    if (outcome.result == grasp::GraspPointResult::kMatchFound && outcome.executed) {
      const Score final_score = score(outcome.X_WG, outcome.grasp);
      success = final_score.success;
      contact_mm = final_score.contact_mm;
      finger_mm = final_score.finger_mm;
      wrong_object += final_score.wrong_object;
      first_attempt_successes +=
          score(outcome.attempts.front().X_WG, outcome.attempts.front().grasp).success;
      executions += static_cast<int>(outcome.attempts.size());
      retried_trials += outcome.attempts.size() > 1;
      rescans += outcome.rescans;
    }
    successes += success;
    std::printf("trial %d%s: %s; located point error %.1f mm; grasp %.1f mm from target (nearest "
                "finger %.1f mm); %s; %s%s\n",
                trial, trial_objects.empty() ? "" : (" (" + object_model->name + ")").c_str(),
                grasp::GraspPointResultName(outcome.result),
                located ? errors_mm.back() : NAN,
                contact_mm, finger_mm,
                !outcome.executed        ? "not executed"
                : !outcome.grasp.contact ? ("no contact: " + outcome.grasp.detail).c_str()
                : !outcome.grasp.held    ? ("not held: " + outcome.grasp.detail).c_str()
                                         : ("held " + outcome.grasp.object_name).c_str(),
                success ? "SUCCESS" : "failed",
                outcome.detail.empty() ? "" : (" (" + outcome.detail + ")").c_str());
    if (outcome.attempts.size() > 1 || !outcome.retry_detail.empty()) {
      // The retries (--max-attempts): each executed candidate and what the robot reported.
      std::string line = absl::StrFormat("  attempts: %d;", outcome.attempts.size());
      for (const grasp::GraspAttempt& attempt : outcome.attempts) {
        const Score attempt_score = score(attempt.X_WG, attempt.grasp);
        absl::StrAppendFormat(&line, " %scandidate %d: %s, %.1f mm from target%s;",
                              attempt.scan > 0 ? absl::StrCat("rescan ", attempt.scan, " ") : "",
                              attempt.candidate,
                              attempt.grasp.held ? "held"
                              : attempt.grasp.contact ? "not held"
                                                      : "no contact",
                              attempt_score.contact_mm, attempt_score.success ? ", SUCCESS" : "");
      }
      line.pop_back();
      if (!outcome.retry_detail.empty()) {
        absl::StrAppend(&line, "; stopped: ", outcome.retry_detail);
      }
      std::printf("%s\n", line.c_str());
    }
    {
      // Each view's match and, where a point was triangulated, its errors there: which views
      // agreed, for reading a failure.
      std::string line = "  views:";
      for (size_t i = 0; i < outcome.views.size(); ++i) {
        const grasp::ViewMatch& view = outcome.views[i];
        absl::StrAppendFormat(&line, " %d: d %.3f%s", static_cast<int>(i), view.match.distance,
                              view.accepted ? "" : " (over the threshold)");
        if (view.voted_uv) {
          absl::StrAppendFormat(&line, ", voted %.0f px from its match",
                                (*view.voted_uv - view.match.uv).norm());
        }
        if (view.observation >= 0 && !view.p_W_depth) absl::StrAppend(&line, ", no depth");
        const int k = view.observation;
        if (outcome.point && k >= 0) {
          const bool in = std::find(outcome.point->inlier_views.begin(),
                                    outcome.point->inlier_views.end(),
                                    k) != outcome.point->inlier_views.end();
          absl::StrAppendFormat(&line, ", %s %.0f px / %.0f mm", in ? "in" : "out",
                                outcome.point->reprojection_error_px[k],
                                1e3 * outcome.point->depth_error_m[k]);
        }
        absl::StrAppend(&line, i + 1 < outcome.views.size() ? ";" : "");
      }
      std::printf("%s\n", line.c_str());
    }
    if (outcome.closer) {
      const grasp::LookCloserView& closer = *outcome.closer;
      std::printf("  closer: d %.3f at (%.0f, %.0f)%s%s; point before %.1f mm from the target%s\n",
                  closer.match.distance, closer.match.uv.x(), closer.match.uv.y(),
                  closer.p_W_depth
                      ? absl::StrFormat(", its depth point %.1f mm from the target and %.1f mm "
                                        "from the point before",
                                        1e3 * (*closer.p_W_depth - p_WTarget).norm(),
                                        1e3 * (*closer.p_W_depth - closer.p_W_before).norm())
                            .c_str()
                      : "",
                  closer.used ? ", used" : "", 1e3 * (closer.p_W_before - p_WTarget).norm(),
                  closer.detail.empty() ? "" : (" (" + closer.detail + ")").c_str());
    }
    if (outcome.plan) {
      // The planned grasp, for reading failures: where it closes relative to the located point.
      const grasp::GraspCandidate& best = outcome.plan->best;
      // GraspPlan::feasible keeps the best 20 at most.
      const int feasible = static_cast<int>(outcome.plan->feasible.size());
      std::printf("  plan: %s, width %.1f mm (opening %.0f mm), antipodal %.0f deg, pads %.0f deg "
                  "(%d+ rays), %.1f mm from the located point, approach %.0f deg from vertical, cost %.2f; %d%s "
                  "feasible of %d poses (%d seeds, %d wall pinches)\n",
                  best.wall_pinch ? "wall pinch" : "pair", 1e3 * best.width_m,
                  1e3 * best.opening_m, best.antipodal_deg, best.pad_normal_deg, best.pad_rays,
                  1e3 * best.target_distance_m,
                  best.approach_from_vertical_deg, best.cost, feasible, feasible >= 20 ? "+" : "",
                  outcome.plan->candidates, outcome.plan->seeds, outcome.plan->wall_pinches);
    }
    if (!out.empty() && !outcome.cloud_W.empty()) {
      // The fused cloud (grey) with the ground-truth target (red), the located point (green)
      // and the planned contacts (blue), for reading a failure in a PLY viewer.
      scene::PlyData ply;
      ply.vertices = outcome.cloud_W;
      ply.colours.assign(ply.vertices.size(), {160, 160, 160});
      const auto mark = [&ply](const Eigen::Vector3d& p, std::array<unsigned char, 3> colour) {
        // A 2 mm cube of points, so that the mark shows among the cloud's.
        for (int i = 0; i < 27; ++i) {
          const Eigen::Vector3d offset(i % 3 - 1, i / 3 % 3 - 1, i / 9 - 1);
          ply.vertices.push_back((p + 0.001 * offset).cast<float>());
          ply.colours.push_back(colour);
        }
      };
      mark(p_WTarget, {255, 0, 0});
      mark(outcome.p_W, {0, 255, 0});
      if (outcome.plan) {
        mark(outcome.plan->best.contact_a_W, {0, 0, 255});
        mark(outcome.plan->best.contact_b_W, {0, 0, 255});
      }
      DON_RETURN_IF_ERROR(
          scene::WritePly(ply, out / absl::StrFormat("trial_%02d_cloud.ply", trial)));
    }
    const grasp::GraspPointLatency& latency = outcome.latency;
    std::printf("  latency ms: capture %.0f, inference %.0f, matching %.0f, triangulation %.0f, "
                "planning %.0f (matching + triangulation + planning %.0f)\n",
                1e3 * latency.capture_s, 1e3 * latency.inference_s, 1e3 * latency.matching_s,
                1e3 * latency.triangulation_s,
                1e3 * latency.planning_s,
                1e3 * (latency.matching_s + latency.triangulation_s + latency.planning_s));
    (void)robot->Reset();
  }
  std::sort(errors_mm.begin(), errors_mm.end());
  const double median = errors_mm.empty() ? NAN : errors_mm[errors_mm.size() / 2];
  std::printf(
      "RESULT trials=%d successes=%d success_rate=%.3f first_attempt_successes=%d "
      "first_attempt_success_rate=%.3f executions=%d retried_trials=%d rescans=%d located=%d "
      "median_point_error_mm=%.1f "
      "wrong_object_grasps=%d absent_trials=%d no_match_correct=%d no_match_rate=%.3f\n",
      trials, successes, static_cast<double>(successes) / trials, first_attempt_successes,
      static_cast<double>(first_attempt_successes) / trials, executions, retried_trials, rescans,
      static_cast<int>(errors_mm.size()), median, wrong_object,
      absent_trials, no_match_correct,
      absent_trials > 0 ? static_cast<double>(no_match_correct) / absent_trials : NAN);
  return absl::OkStatus();
}

}  // namespace

int RunGrasp(int argc, char** argv) {
  auto flags = Flags::Parse(argc, argv, 2,
                            {"model", "reference-scene", "reference-frame", "pixel", "trials",
                             "deformation", "seed", "out", "threshold", "distractors",
                             "max-samples", "max-unobserved-fraction", "min-pad-support-mm",
                             "max-pad-normal-deg", "pad-compliance-mm",
                             "views", "collision-margin-mm", "contact-margin-mm", "absent-trials",
                             "min-views", "max-antipodal-deg", "antipodal-scale-deg",
                             "reference-keypoint", "trial-objects",
                             "finger-pad-mm", "axis-directions", "contact-depths-mm",
                             "max-reprojection-px", "search-min-height-mm", "sample-radius-mm",
                             "normal-radius-mm", "smooth-radius-mm", "min-width-mm", "wall-thickness-mm",
                             "wall-pinch-cost", "pre-grasp-clearance-mm", "vote", "look-closer",
                             "look-closer-distance-mm", "look-closer-radius-mm",
                             "look-closer-min-elevation-deg", "look-closer-fuse",
                             "look-closer-mode",
                             "look-closer-max-move-mm", "target-distance-scale-mm", "approach-weight", "oracle-matches",
                             "crop-cloud", "planner-threads", "max-attempts",
                             "retry-min-distance-mm", "retry-min-angle-deg", "retry-rescan",
                             "vote-candidates", "vote-radius-px", "vote-skip-back-faces",
                             "vote-mean-score"});
  if (!flags.ok()) return ExitCodeFor(flags.status(), "grasp");
  return ExitCodeFor(Grasp(*flags), "grasp");
}

}  // namespace don::tools
