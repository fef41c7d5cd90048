// `don grasp`: the user's click -> a grasp in new scenes, on the simulated robot (paper §5.4).
//
// A reference pixel in a frame of a collected scene defines the point (--pixel U,V, --pixel
// mask-centre, or --reference-keypoint NAME: the ground-truth projection of that keypoint).
// Each trial is core's grasp::RunGraspTrial, the trial GraspingService runs for a
// GraspPointRequest.simulated_trial: the target (the clicked object, or with --trial-objects
// another instance of its class and its same-named keypoint) is placed with the --distractors
// at a random pose, deformed and relit, all from seed --seed + trial; the robot visits the
// viewpoint ring, the model finds the best match in each view, the views are triangulated, a
// grasp is planned on the fused cloud and executed, and the result is scored with simulator
// ground truth (core/grasp/grasp_trial.h). --absent-trials N adds N trials without the target,
// scored by whether the pipeline reports NO_MATCH. --out DIR writes the reference and every
// view with its match marked (PNG) and each trial's fused cloud with the truth marked (PLY).
// --oracle-matches 1 (a diagnostic) replaces the model's matches by the target's true pixel.
// The pipeline's options come from core's table (core/grasp/pipeline_option_table.h), which
// also checks their ranges: its defaults, then --pipeline-config FILE, then the flags given
// (--print-pipeline-config prints them as such a file). `don grasp --help` lists every flag.

#include <climits>
#include <cstdio>
#include <filesystem>
#include <limits>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "core/common/status_macros.h"
#include "core/grasp/descriptor_matcher.h"
#include "core/sim_robot/sim_trial.h"
#include "core/grasp/viewpoint_ring.h"
#include "core/model/descriptor_model.h"
#include "core/model/model_folder.h"
#include "core/model/reference_views.h"
#include "core/scene/scene_log.h"
#include "core/sim/surface_lookup.h"
#include "opencv2/imgproc.hpp"
#include "tools/commands.h"
#include "tools/flags.h"
#include "tools/grasp_flags.h"
#include "tools/grasp_report.h"

namespace don::tools {
namespace fs = std::filesystem;
namespace {

constexpr double kAny = std::numeric_limits<double>::max();

// The reference pixel: --pixel U,V, --pixel mask-centre (the mask pixel nearest the mask's
// centroid) or --reference-keypoint NAME.
absl::StatusOr<cv::Point> ReferencePixel(const Flags& flags, const scene::SceneLog& log, int frame,
                                         const sim::ObjectLibrary& library) {
  const std::string keypoint = flags.String("reference-keypoint");
  if (!keypoint.empty()) {
    absl::StatusOr<grasp::KeypointClick> click =
        grasp::ReferenceKeypointPixel(log.scene_dir(), frame, keypoint, library);
    if (!click.ok()) {
      return absl::Status(click.status().code(),
                          absl::StrCat("--reference-keypoint: ", click.status().message()));
    }
    std::printf("reference keypoint '%s' of %s at pixel (%d, %d) of frame %d\n", keypoint.c_str(),
                click->object_name.c_str(), click->u, click->v, frame);
    return cv::Point(click->u, click->v);
  }
  if (flags.String("pixel") == "mask-centre") {
    DON_ASSIGN_OR_RETURN(cv::Mat mask, log.ReadMask(frame));
    const cv::Moments moments = cv::moments(mask, true);
    if (moments.m00 < 1)
      return absl::FailedPreconditionError("the reference frame's mask is empty");
    const cv::Point2d centre(moments.m10 / moments.m00, moments.m01 / moments.m00);
    cv::Point best(-1, -1);
    for (int r = 0; r < mask.rows; ++r)
      for (int c = 0; c < mask.cols; ++c)
        if (mask.at<uint8_t>(r, c) && (best.x < 0 || cv::norm(cv::Point2d(c, r) - centre) <
                                                         cv::norm(cv::Point2d(best) - centre)))
          best = cv::Point(c, r);
    return best;
  }
  const std::vector<std::string> pixel = absl::StrSplit(flags.String("pixel"), ',');
  int u = -1, v = -1;
  if (pixel.size() != 2 || !absl::SimpleAtoi(pixel[0], &u) || !absl::SimpleAtoi(pixel[1], &v)) {
    return absl::InvalidArgumentError(
        "--pixel U,V (reference pixel, full resolution), --pixel mask-centre or "
        "--reference-keypoint NAME is required");
  }
  return cv::Point(u, v);
}

absl::Status Grasp(const Flags& flags) {
  if (flags.Has("print-pipeline-config")) return PrintPipelineConfig(flags);
  const fs::path model_path = flags.String("model"), scene_dir = flags.String("reference-scene");
  if (model_path.empty() || scene_dir.empty()) {
    return absl::InvalidArgumentError("--model FILE and --reference-scene DIR are required");
  }
  DON_RETURN_IF_ERROR(CheckPipelineFlags(flags));
  const std::string keypoint = flags.String("reference-keypoint");
  const std::vector<std::string> trial_objects = flags.List("trial-objects");
  if (flags.Has("reference-keypoint") && keypoint.empty()) {
    return absl::InvalidArgumentError("--reference-keypoint needs a keypoint name, e.g. heel");
  }
  if (!keypoint.empty() && flags.Has("pixel")) {
    return absl::InvalidArgumentError("give either --pixel or --reference-keypoint, not both");
  }
  if (!trial_objects.empty() && keypoint.empty()) {
    return absl::InvalidArgumentError(
        "--trial-objects needs --reference-keypoint NAME: on another instance, the target is "
        "the same-named keypoint");
  }
  DON_ASSIGN_OR_RETURN(const int frame, flags.Int("reference-frame", 0, 0, 1 << 30));
  DON_ASSIGN_OR_RETURN(const int trials, flags.Int("trials", 5, 1, 1000));
  DON_ASSIGN_OR_RETURN(const int absent_trials, flags.Int("absent-trials", 0, 0, 1000));
  DON_ASSIGN_OR_RETURN(const int seed, flags.Int("seed", 100, 0, 1 << 30));
  DON_ASSIGN_OR_RETURN(const double deformation, flags.Double("deformation", 0.6, -kAny, kAny));
  DON_ASSIGN_OR_RETURN(const int oracle, flags.Int("oracle-matches", 0, 0, 1));
  const fs::path out = flags.String("out");

  // The reference: its pixel, the clicked point's truth and what each trial aims at.
  DON_ASSIGN_OR_RETURN(scene::SceneLog log, scene::SceneLog::Open(scene_dir));
  DON_ASSIGN_OR_RETURN(const cv::Mat reference_rgb, log.ReadRgb(frame));
  DON_ASSIGN_OR_RETURN(sim::ObjectLibrary library, sim::ObjectLibrary::Create());
  DON_ASSIGN_OR_RETURN(const cv::Point pixel, ReferencePixel(flags, log, frame, library));
  if (!cv::Rect(0, 0, reference_rgb.cols, reference_rgb.rows).contains(pixel)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("pixel (%d, %d) outside the %dx%d reference "
                        "image",
                        pixel.x, pixel.y, reference_rgb.cols, reference_rgb.rows));
  }
  DON_ASSIGN_OR_RETURN(const grasp::ClickedPoint clicked,
                       grasp::ClickedPointFromGroundTruth(scene_dir, frame, pixel.x, pixel.y));
  absl::StatusOr<std::vector<grasp::TrialObject>> targets =
      grasp::TrialTargets(library, clicked, keypoint, trial_objects);
  if (!targets.ok()) {
    return absl::Status(targets.status().code(),
                        absl::StrCat("--trial-objects: ", targets.status().message()));
  }
  grasp::TrialSetup setup;
  setup.deformation = deformation;
  for (const std::string& name : flags.List("distractors")) {
    DON_ASSIGN_OR_RETURN(auto distractor, library.Load(name));
    setup.distractors.push_back(distractor);
  }
  for (const grasp::TrialObject& target : *targets) {  // core's check; the flag's name
    setup.target = target;
    const absl::Status valid = grasp::ValidateTrialSetup(setup);
    if (!valid.ok()) return absl::InvalidArgumentError(absl::StrCat("--", valid.message()));
  }

  // The model: weights, training width, threshold; the reference descriptor.
  DON_ASSIGN_OR_RETURN(const model::ModelFolder folder, model::ReadModelFolder(model_path));
  DON_ASSIGN_OR_RETURN(auto model, model::DescriptorModel::Load(folder.weights_path.string()));
  const model::DescribeFunction describe = [&model](const cv::Mat& rgb) {
    return model->Compute(rgb);
  };
  // As GraspingService.SetReference: averaged over the reference scene's frames that see the
  // point (model/reference_views.h) when the scene is processed.
  model::ReferenceViewsOptions reference_views;
  DON_ASSIGN_OR_RETURN(reference_views.max_views,
                       flags.Int("reference-views", reference_views.max_views, 1, 64));
  DON_ASSIGN_OR_RETURN(
      model::MultiViewReference averaged,
      model::SceneReferenceDescriptor(
          log, frame, pixel, model::DescribeSceneFrames(log, describe, folder.image_width),
          reference_views));
  PrintReference(pixel.x, pixel.y, frame, averaged);
  std::vector<float> reference = std::move(averaged.descriptor);
  grasp::GraspPipelineOptions options;
  DON_ASSIGN_OR_RETURN(options.match_threshold,
                       flags.Double("threshold", folder.DefaultMatchThreshold(), -kAny, kAny));
  DON_ASSIGN_OR_RETURN(std::unique_ptr<robot::SimRobot> robot,
                       MakeGraspRobot(flags, static_cast<uint32_t>(seed)));
  grasp::ViewpointRingOptions ring;
  ring.target_W = robot->world().workspace_centre_W();
  DON_ASSIGN_OR_RETURN(ring.count, flags.Int("views", ring.count, INT_MIN, INT_MAX));
  absl::StatusOr<std::vector<geometry::RigidTransform>> ring_X_WC = grasp::ViewpointRing(ring);
  if (!ring_X_WC.ok()) {  // core's range check, named by the flag
    return absl::InvalidArgumentError(absl::StrCat("--views: ", ring_X_WC.status().message()));
  }
  options.viewpoints_X_WC = *std::move(ring_X_WC);
  DON_RETURN_IF_ERROR(ApplyPipelineFlags(flags, &options));
  DON_ASSIGN_OR_RETURN(const grasp::GraspPipeline pipeline, grasp::GraspPipeline::Create(options));
  if (!out.empty()) {
    fs::create_directories(out);
    cv::Mat picture = reference_rgb.clone();
    cv::circle(picture, pixel, 6, cv::Scalar(0, 255, 0), 2, cv::LINE_AA);
    DON_RETURN_IF_ERROR(scene::WriteImage(out / "reference.png", picture));
  }

  // The trials: the model's matcher (or the oracle's), wrapped to draw each view's match.
  const grasp::Matcher model_matcher =
      grasp::MakeDescriptorMatcher(describe, folder.image_width, std::move(reference));
  int trial = 0, view = 0;
  const grasp::Matcher matcher =
      [&](const cv::Mat& rgb, const cv::Mat& search_mask) -> absl::StatusOr<grasp::PixelMatch> {
    grasp::PixelMatch match;
    if (oracle == 1) {
      // The target's pixel whose rest-surface point is nearest the target's, at distance 0.
      match.distance = std::numeric_limits<double>::infinity();
      for (const sim::PlacedObject& placed : robot->world().objects()) {
        if (!setup.target || placed.model != setup.target->model) continue;
        if (const auto found =
                sim::NearestSurfacePixel(robot->last_ground_truth(), placed.instance_id,
                                         setup.target->p_O.cast<double>(), search_mask)) {
          match.uv = found->uv;
          match.distance = 0;
        }
      }
      return match;
    }
    DON_ASSIGN_OR_RETURN(match, model_matcher(rgb, search_mask));
    if (!out.empty()) {
      cv::Mat picture = rgb.clone();
      cv::circle(picture, cv::Point(static_cast<int>(match.uv.x()), static_cast<int>(match.uv.y())),
                 6, cv::Scalar(0, 255, 0), 2, cv::LINE_AA);
      (void)scene::WriteImage(out / absl::StrFormat("trial_%02d_view_%d.png", trial, view),
                              picture);
    }
    ++view;
    return match;
  };
  GraspTrialTotals totals;
  for (trial = 0; trial < trials + absent_trials; ++trial, view = 0) {
    setup.target.reset();
    if (trial < trials) setup.target = (*targets)[static_cast<size_t>(trial) % targets->size()];
    setup.seed = static_cast<uint32_t>(seed) + static_cast<uint32_t>(trial);
    DON_ASSIGN_OR_RETURN(const grasp::GraspTrialResult result,
                         grasp::RunGraspTrial(*robot, pipeline, matcher, setup));
    const bool named = !trial_objects.empty() && setup.target;
    PrintGraspTrial(trial, named ? " (" + setup.target->model->name + ")" : "", result);
    if (!out.empty()) DON_RETURN_IF_ERROR(WriteGraspTrialCloud(out, trial, result));
    totals.Add(result);
    (void)robot->Reset();
  }
  totals.PrintResult();
  return absl::OkStatus();
}

}  // namespace

Command GraspCommand() {
  return {"grasp", "--model FILE --reference-scene DIR (--pixel U,V | --reference-keypoint NAME)",
          "grasp the clicked point of a reference image in new simulated scenes", GraspFlags(),
          Grasp};
}

}  // namespace don::tools
