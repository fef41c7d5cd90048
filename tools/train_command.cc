// `don train`: self-supervised training on processed scenes; `don evaluate`: correspondence
// metrics against simulator ground truth.

#include <cstdio>
#include <filesystem>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "core/common/status_macros.h"
#include "core/eval/correspondence_eval.h"
#include "core/training/presets.h"
#include "core/training/trainer.h"
#include "tools/commands.h"
#include "tools/flags.h"
#include "tools/progress.h"
#include "yaml-cpp/yaml.h"

namespace don::tools {
namespace fs = std::filesystem;

namespace {

// Scene folders from --scenes A,B,... and/or --scenes-root DIR (every child with processed/).
absl::StatusOr<std::vector<fs::path>> SceneList(const Flags& flags) {
  std::vector<fs::path> scenes;
  for (const auto& s : flags.List("scenes")) scenes.emplace_back(s);
  const std::string root = flags.String("scenes-root");
  if (!root.empty()) {
    if (!fs::is_directory(root)) {
      return absl::InvalidArgumentError(absl::StrCat("--scenes-root ", root, " is not a folder"));
    }
    std::vector<fs::path> found;
    for (const auto& entry : fs::directory_iterator(root)) {
      if (fs::is_directory(entry.path() / "processed")) found.push_back(entry.path());
    }
    std::sort(found.begin(), found.end());
    scenes.insert(scenes.end(), found.begin(), found.end());
  }
  if (scenes.empty()) {
    return absl::InvalidArgumentError("give scenes with --scenes A,B,... or --scenes-root DIR");
  }
  return scenes;
}

}  // namespace

namespace {

absl::Status TrainFromFlags(const Flags& flags) {
  training::TrainerOptions o;
  DON_RETURN_IF_ERROR(training::ApplyTrainingPreset(flags.String("preset", "cpu-default"), &o));
  DON_ASSIGN_OR_RETURN(o.scenes, SceneList(flags));
  o.output_dir = flags.String("out");
  if (o.output_dir.empty()) return absl::InvalidArgumentError("--out DIR is required");
  DON_ASSIGN_OR_RETURN(o.steps, flags.Int("steps", o.steps, 1, 1000000));
  DON_ASSIGN_OR_RETURN(o.pairs_per_step, flags.Int("pairs-per-step", o.pairs_per_step, 1, 64));
  DON_ASSIGN_OR_RETURN(o.dataset.image_width,
                       flags.Int("width", o.dataset.image_width, 16, 4096));
  o.dataset.image_height = o.dataset.image_width * 3 / 4;
  DON_ASSIGN_OR_RETURN(o.model.descriptor_dim, flags.Int("dim", o.model.descriptor_dim, 1, 512));
  DON_ASSIGN_OR_RETURN(o.num_threads, flags.Int("threads", 2, 1, 64));
  DON_ASSIGN_OR_RETURN(int seed, flags.Int("seed", 1, 0, 1 << 30));
  o.seed = seed;
  DON_ASSIGN_OR_RETURN(o.learning_rate, flags.Double("lr", o.learning_rate, 1e-7, 1.0));
  DON_ASSIGN_OR_RETURN(o.checkpoint_every, flags.Int("checkpoint-every", o.checkpoint_every, 1, 1000000));
  if (flags.Has("backbone")) {
    DON_ASSIGN_OR_RETURN(o.model.backbone, model::ParseBackbone(flags.String("backbone")));
  }
  if (flags.Has("decoder")) {
    DON_ASSIGN_OR_RETURN(o.model.decoder, model::ParseDecoder(flags.String("decoder")));
  }
  if (flags.Has("loss")) o.loss.type = flags.String("loss");
  DON_ASSIGN_OR_RETURN(o.matches_per_pair, flags.Int("matches", o.matches_per_pair, 1, 1000000));
  DON_ASSIGN_OR_RETURN(o.background_randomization_probability,
                       flags.Double("background-randomization",
                                    o.background_randomization_probability, 0.0, 1.0));
  DON_ASSIGN_OR_RETURN(o.loss.temperature, flags.Double("temperature", o.loss.temperature, 1e-4, 10));
  o.initial_weights = flags.String("init", "");
  ProgressBar bar("train");
  DON_ASSIGN_OR_RETURN(
      training::TrainingResult result,
      training::Train(o, [&](const training::TrainingProgress& p) {
        bar.Update(p.step, p.total_steps,
                   absl::StrFormat("steps  loss %.4f  hard-neg %.3f  %.2f steps/s", p.loss,
                                   p.hard_negative_rate, p.steps_per_second)
                       .c_str());
        return true;
      }));
  bar.Finish();
  std::printf("model: %s (%d steps, resumed from %d, %.1f s)\n", result.model_path.c_str(),
              result.steps, result.resumed_from_step, result.seconds);
  std::printf("RESULT steps=%d seconds=%.1f final_loss=%.5f seconds_per_step=%.3f\n",
              result.steps, result.seconds, result.final_loss,
              result.seconds / std::max(1, result.steps - result.resumed_from_step));
  return absl::OkStatus();
}

int ModelWidth(const fs::path& model_path) {
  try {
    const YAML::Node config = YAML::LoadFile((model_path.parent_path() / "config.yaml").string());
    if (config["image_width"]) return config["image_width"].as<int>();
  } catch (const YAML::Exception&) {
  }
  return 320;
}

absl::Status EvaluateFromFlags(const Flags& flags) {
  DON_ASSIGN_OR_RETURN(std::vector<fs::path> scenes, SceneList(flags));
  const std::vector<std::string> model_paths = flags.List("models");
  std::vector<std::unique_ptr<model::DescriptorModel>> owned;
  std::vector<eval::ModelUnderTest> models;
  for (const auto& path : model_paths) {
    DON_ASSIGN_OR_RETURN(auto loaded, model::DescriptorModel::Load(path));
    models.push_back({fs::path(path).parent_path().filename().string(), loaded.get(),
                      ModelWidth(path)});
    owned.push_back(std::move(loaded));
  }
  if (flags.Has("untrained")) {
    model::ModelConfig config;
    config.backbone = model::Backbone::kResNet18;
    config.descriptor_dim = 16;
    DON_ASSIGN_OR_RETURN(auto untrained, model::DescriptorModel::Create(config));
    models.push_back({"untrained resnet18", untrained.get(), 320});
    owned.push_back(std::move(untrained));
  }
  eval::EvalOptions options;
  options.object = flags.String("object");
  DON_ASSIGN_OR_RETURN(options.pairs, flags.Int("pairs", 30, 1, 100000));
  DON_ASSIGN_OR_RETURN(options.queries_per_pair, flags.Int("queries", 20, 1, 10000));
  options.cross_scene = flags.String("pairing", "cross-scene") != "within-scene";
  DON_ASSIGN_OR_RETURN(int seed, flags.Int("seed", 1, 0, 1 << 30));
  options.seed = seed;
  DON_ASSIGN_OR_RETURN(eval::EvalReport report,
                       eval::EvaluateCorrespondences(models, scenes, options));
  std::printf("%s", report.Table().c_str());
  const std::string json = flags.String("json");
  if (!json.empty()) {
    FILE* out = std::fopen(json.c_str(), "w");
    if (!out) return absl::PermissionDeniedError(absl::StrCat("cannot write ", json));
    std::fputs(report.Json().c_str(), out);
    std::fclose(out);
  }
  std::printf("%s\n", report.ResultLine().c_str());
  return absl::OkStatus();
}

}  // namespace

int RunTrain(int argc, char** argv) {
  auto flags = Flags::Parse(argc, argv, 2,
                            {"scenes", "scenes-root", "out", "preset", "steps", "pairs-per-step",
                             "width", "dim", "threads", "seed", "lr", "backbone", "loss", "init",
                             "checkpoint-every", "decoder", "matches", "temperature",
                             "background-randomization"});
  if (!flags.ok()) return ExitCodeFor(flags.status(), "train");
  return ExitCodeFor(TrainFromFlags(*flags), "train");
}

int RunEvaluate(int argc, char** argv) {
  auto flags = Flags::Parse(argc, argv, 2,
                            {"scenes", "scenes-root", "models", "object", "pairs", "queries",
                             "pairing", "seed", "json"},
                            {"untrained"});
  if (!flags.ok()) return ExitCodeFor(flags.status(), "evaluate");
  return ExitCodeFor(EvaluateFromFlags(*flags), "evaluate");
}

}  // namespace don::tools
