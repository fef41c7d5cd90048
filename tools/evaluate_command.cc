// `don evaluate`: correspondence metrics against simulator ground truth.
//
//   don evaluate --scenes A,B --models M1,M2 [--untrained] [--pairs N] [--queries K]
//       [--pairing within-scene] [--baselines sift,orb,sift-oriented,orb-oriented|none]
//       [--baseline-stride 4] [--sift-bin 8] [--json F] [--plots DIR [--heatmaps 4]
//       [--descriptor-frames 3]] [--pixel-search] [--reference-views 1]
//   don evaluate --keypoints --scenes A,B,... --models M1,M2 [--category shoe]
//       [--target-objects O1,O2] [--pairs N] [--seed S] [--json F]
//       cross-instance keypoints: the same-named keypoint on a DIFFERENT instance of the class
//       (core/eval/keypoint_eval.h); --target-objects restricts frame B to those instances.

#include <cstdio>
#include <filesystem>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/common/status_macros.h"
#include "core/eval/correspondence_eval.h"
#include "core/eval/keypoint_eval.h"
#include "core/model/descriptor_model.h"
#include "core/model/model_folder.h"
#include "tools/commands.h"
#include "tools/flags.h"

namespace don::tools {
namespace fs = std::filesystem;

namespace {

// The model's training width (its folder's config.yaml); 320 for weights without one.
absl::StatusOr<eval::ModelUnderTest> ModelFromFolder(const fs::path& model_path,
                                                     const model::DescriptorModel* loaded) {
  DON_ASSIGN_OR_RETURN(const model::ModelFolder folder, model::ReadModelFolder(model_path));
  return eval::ModelUnderTest{model_path.parent_path().filename().string(), loaded,
                              folder.image_width > 0 ? folder.image_width : 320};
}
absl::Status WriteJson(const std::string& json, const std::string& text) {
  if (json.empty()) return absl::OkStatus();
  FILE* out = std::fopen(json.c_str(), "w");
  if (!out) return absl::PermissionDeniedError(absl::StrCat("cannot write ", json));
  std::fputs(text.c_str(), out);
  std::fclose(out);
  return absl::OkStatus();
}

absl::Status EvaluateKeypointsFromFlags(const Flags& flags, const std::vector<fs::path>& scenes,
                                        const std::vector<eval::ModelUnderTest>& models) {
  for (const char* flag : {"object", "queries", "pairing", "baselines", "baseline-stride",
                           "sift-bin", "plots", "heatmaps", "descriptor-frames", "subpixel",
                           "pixel-search", "reference-views"}) {
    if (flags.Has(flag)) {
      return absl::InvalidArgumentError(
          absl::StrCat("--", flag,
                       " does not apply to --keypoints (its flags: --scenes, "
                       "--scenes-root, --models, --untrained, --category, --target-objects, "
                       "--pairs, --seed, --json)"));
    }
  }
  eval::KeypointEvalOptions options;
  options.category = flags.String("category");
  options.target_objects = flags.List("target-objects");
  DON_ASSIGN_OR_RETURN(options.pairs, flags.Int("pairs", options.pairs, 1, 100000));
  DON_ASSIGN_OR_RETURN(const int seed,
                       flags.Int("seed", static_cast<int>(options.seed), 0, 1 << 30));
  options.seed = seed;
  DON_ASSIGN_OR_RETURN(eval::KeypointEvalReport report,
                       eval::EvaluateKeypoints(models, scenes, options));
  std::printf("%s", report.Table().c_str());
  DON_RETURN_IF_ERROR(WriteJson(flags.String("json"), report.Json()));
  std::printf("%s\n", report.ResultLine().c_str());
  return absl::OkStatus();
}

absl::Status EvaluateFromFlags(const Flags& flags) {
  DON_ASSIGN_OR_RETURN(std::vector<fs::path> scenes, SceneList(flags));
  if (!flags.Has("keypoints")) {
    for (const char* flag : {"category", "target-objects"}) {
      if (flags.Has(flag)) {
        return absl::InvalidArgumentError(absl::StrCat("--", flag, " needs --keypoints"));
      }
    }
  }
  const std::vector<std::string> model_paths = flags.List("models");
  std::vector<std::unique_ptr<model::DescriptorModel>> owned;
  std::vector<eval::ModelUnderTest> models;
  DON_ASSIGN_OR_RETURN(const int threads, flags.Int("threads", 2, 1, 64));
  for (const auto& path : model_paths) {
    DON_ASSIGN_OR_RETURN(auto loaded, model::DescriptorModel::Load(path, threads));
    DON_ASSIGN_OR_RETURN(eval::ModelUnderTest under_test, ModelFromFolder(path, loaded.get()));
    models.push_back(std::move(under_test));
    owned.push_back(std::move(loaded));
  }
  if (flags.Has("untrained")) {
    model::ModelConfig config;
    config.backbone = model::Backbone::kResNet18;
    config.descriptor_dim = 16;
    config.num_threads = threads;
    DON_ASSIGN_OR_RETURN(auto untrained, model::DescriptorModel::Create(config));
    models.push_back({"untrained resnet18", untrained.get(), 320});
    owned.push_back(std::move(untrained));
  }
  if (flags.Has("keypoints")) return EvaluateKeypointsFromFlags(flags, scenes, models);
  eval::EvalOptions options;
  options.object = flags.String("object");
  DON_ASSIGN_OR_RETURN(options.pairs, flags.Int("pairs", options.pairs, 1, 100000));
  DON_ASSIGN_OR_RETURN(options.queries_per_pair,
                       flags.Int("queries", options.queries_per_pair, 1, 10000));
  options.cross_scene = flags.String("pairing", "cross-scene") != "within-scene";
  if (flags.Has("subpixel") && flags.Has("pixel-search")) {
    return absl::InvalidArgumentError("--subpixel and --pixel-search exclude each other");
  }
  options.subpixel = !flags.Has("pixel-search");
  DON_ASSIGN_OR_RETURN(options.reference_views,
                       flags.Int("reference-views", options.reference_views, 1, 64));
  DON_ASSIGN_OR_RETURN(const int seed,
                       flags.Int("seed", static_cast<int>(options.seed), 0, 1 << 30));
  options.seed = seed;
  const eval::DenseFeatureOptions feature_defaults;
  DON_ASSIGN_OR_RETURN(const int stride,
                       flags.Int("baseline-stride", feature_defaults.stride_px, 1, 64));
  DON_ASSIGN_OR_RETURN(const double sift_bin,
                       flags.Double("sift-bin", feature_defaults.sift_bin_px, 1.0, 64.0));
  const std::vector<std::string> baselines =
      flags.Has("baselines") ? flags.List("baselines") : std::vector<std::string>{"sift", "orb"};
  for (const auto& name : baselines) {
    if (name == "none") continue;
    eval::DenseFeatureOptions feature;
    feature.stride_px = stride;
    feature.sift_bin_px = static_cast<float>(sift_bin);
    feature.oriented = absl::EndsWith(name, "-oriented");
    const std::string kind = feature.oriented ? name.substr(0, name.size() - 9) : name;
    if (kind == "sift") {
      feature.kind = eval::FeatureKind::kSift;
    } else if (kind == "orb") {
      feature.kind = eval::FeatureKind::kOrb;
    } else {
      return absl::InvalidArgumentError(absl::StrCat(
          "--baselines: unknown '", name, "' (sift, orb, sift-oriented, orb-oriented, none)"));
    }
    options.feature_baselines.push_back(feature);
  }
  const std::string plots = flags.String("plots");
  if (!plots.empty()) {
    DON_ASSIGN_OR_RETURN(options.heatmap_queries, flags.Int("heatmaps", 4, 0, 1000));
    DON_ASSIGN_OR_RETURN(options.descriptor_frames, flags.Int("descriptor-frames", 3, 0, 100));
  }
  DON_ASSIGN_OR_RETURN(eval::EvalReport report,
                       eval::EvaluateCorrespondences(models, scenes, options));
  std::printf("%s", report.Table().c_str());
  if (!plots.empty()) {
    DON_ASSIGN_OR_RETURN(std::vector<fs::path> written, eval::WritePlots(report, plots));
    for (const auto& path : written) std::printf("wrote %s\n", path.c_str());
  }
  DON_RETURN_IF_ERROR(WriteJson(flags.String("json"), report.Json()));
  std::printf("%s\n", report.ResultLine().c_str());
  return absl::OkStatus();
}

}  // namespace

Command EvaluateCommand() {
  const eval::EvalOptions defaults;
  const eval::KeypointEvalOptions keypoint_defaults;
  const eval::DenseFeatureOptions feature_defaults;
  return {
      "evaluate", "--scenes A,B | --scenes-root DIR --models M1,M2",
      "correspondence metrics against simulator ground truth (--keypoints: cross-instance)",
      WithSceneListFlags(
          {{"models", "M1,M2", "none", "model weights (model.pt of trained model folders)"},
           {"untrained", "", "", "also evaluate an untrained resnet18 (D=16)"},
           {"threads", "N", "2", "CPU threads for the networks, 1..64"},
           {"keypoints", "", "", "cross-instance keypoints instead of correspondences"},
           {"object", "NAME", "the first object of each pair's scene A", "object of the queries"},
           {"pairs", "N",
            absl::StrCat(defaults.pairs, " (--keypoints: ", keypoint_defaults.pairs, ")"),
            "image pairs"},
           {"queries", "K", absl::StrCat(defaults.queries_per_pair), "query pixels per pair"},
           {"pairing", "P", "cross-scene", "cross-scene or within-scene pairs"},
           {"seed", "N", absl::StrCat(defaults.seed), "sampling seed"},
           {"json", "FILE", "none", "also write the report as JSON to FILE"},
           {"baselines", "B,C", "sift,orb",
            "feature baselines: sift, orb, sift-oriented, orb-oriented, or none"},
           {"baseline-stride", "PX", absl::StrCat(feature_defaults.stride_px),
            "dense feature grid stride, 1..64"},
           {"sift-bin", "PX", absl::StrCat(feature_defaults.sift_bin_px), "SIFT bin width, 1..64"},
           {"subpixel", "", "",
            "sub-pixel best-match search for the networks, as GraspPoint's matcher (the default)"},
           {"pixel-search", "", "",
            "the networks' best descriptor pixel instead of the sub-pixel search"},
           {"reference-views", "N", absl::StrCat(defaults.reference_views),
            "average each query's descriptor over up to N views of its scene that see the point "
            "(rendered depth and poses), 1..64"},
           {"plots", "DIR", "none", "write plots, heatmaps and descriptor images to DIR"},
           {"heatmaps", "N", "4", "with --plots: queries drawn as heatmaps"},
           {"descriptor-frames", "N", "3", "with --plots: frames drawn as descriptor images"},
           {"category", "C", "the first scene's keypointed object's",
            "with --keypoints: the object class"},
           {"target-objects", "A,B", "none",
            "with --keypoints: frame B from these instances only, frame A from the others"}}),
      EvaluateFromFlags};
}

}  // namespace don::tools
