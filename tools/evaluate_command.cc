// `don evaluate`: correspondence metrics against simulator ground truth.

#include <cstdio>
#include <filesystem>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/common/status_macros.h"
#include "core/eval/correspondence_eval.h"
#include "core/model/descriptor_model.h"
#include "tools/commands.h"
#include "tools/flags.h"
#include "yaml-cpp/yaml.h"

namespace don::tools {
namespace fs = std::filesystem;

namespace {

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

int RunEvaluate(int argc, char** argv) {
  auto flags = Flags::Parse(argc, argv, 2,
                            {"scenes", "scenes-root", "models", "object", "pairs", "queries",
                             "pairing", "seed", "json"},
                            {"untrained"});
  if (!flags.ok()) return ExitCodeFor(flags.status(), "evaluate");
  return ExitCodeFor(EvaluateFromFlags(*flags), "evaluate");
}

}  // namespace don::tools
