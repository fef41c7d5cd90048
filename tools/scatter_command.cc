// `don scatter`: where a model puts each object in descriptor space (paper Fig. 5a/b).
//
//   don scatter --model M --scenes A,B,C | --scenes-root DIR [--frames 4] [--pixels 2000]
//       [--background N] [--seed 1] [--out scatter.png] [--json F] [--title T]
//
// Samples pixels inside the processed object masks of single-object scenes, groups them by the
// scenes' object labels, draws the descriptors (D=2 directly, D>2 on two principal components)
// and prints the leave-one-frame-out nearest-neighbour agreement between objects.

#include <cstdio>
#include <filesystem>
#include <opencv2/imgcodecs.hpp>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/common/status_macros.h"
#include "core/eval/descriptor_scatter.h"
#include "core/model/descriptor_model.h"
#include "core/model/model_folder.h"
#include "tools/commands.h"
#include "tools/flags.h"

namespace don::tools {
namespace fs = std::filesystem;

namespace {

absl::StatusOr<int> ModelWidth(const fs::path& model_path) {
  DON_ASSIGN_OR_RETURN(const model::ModelFolder folder, model::ReadModelFolder(model_path));
  if (folder.image_width > 0) return folder.image_width;
  return absl::InvalidArgumentError(absl::StrCat(
      "--model: ", (folder.dir / model::kConfigFileName).string(), " has no image_width"));
}

absl::Status ScatterFromFlags(const Flags& flags) {
  const std::string model_path = flags.String("model");
  if (model_path.empty()) return absl::InvalidArgumentError("--model M is required");
  DON_ASSIGN_OR_RETURN(std::vector<fs::path> scenes, SceneList(flags));
  eval::ScatterOptions options;
  DON_ASSIGN_OR_RETURN(options.frames_per_scene,
                       flags.Int("frames", options.frames_per_scene, 1, 1000));
  DON_ASSIGN_OR_RETURN(options.pixels_per_object,
                       flags.Int("pixels", options.pixels_per_object, 1, 20000));
  DON_ASSIGN_OR_RETURN(options.background_pixels,
                       flags.Int("background", options.background_pixels, 0, 20000));
  DON_ASSIGN_OR_RETURN(const int seed,
                       flags.Int("seed", static_cast<int>(options.seed), 0, 1 << 30));
  options.seed = seed;
  DON_ASSIGN_OR_RETURN(options.image_width, ModelWidth(model_path));
  DON_ASSIGN_OR_RETURN(auto model, model::DescriptorModel::Load(model_path));
  DON_ASSIGN_OR_RETURN(eval::DescriptorScatter scatter,
                       eval::SampleDescriptorScatter(*model, scenes, options));
  const std::string name = fs::path(model_path).parent_path().filename().string();
  for (const auto& g : scatter.groups) {
    std::printf("%-24s %6d pixels%s\n", g.label.c_str(), g.descriptors.rows,
                g.background ? " (background, not in the agreement)" : "");
  }
  std::printf("D=%d  nearest-neighbour same object: %.3f  (chance %.3f)\n", scatter.dim,
              scatter.nn_same_object, scatter.chance);
  const std::string out = flags.String("out");
  if (!out.empty()) {
    const cv::Mat image = eval::DrawDescriptorScatter(
        scatter, flags.String("title", absl::StrCat(name, ": descriptors of each object")));
    if (!cv::imwrite(out, image))
      return absl::PermissionDeniedError(absl::StrCat("cannot write ", out));
    std::printf("wrote %s\n", out.c_str());
  }
  const std::string result = absl::StrFormat(
      "RESULT model=%s dim=%d objects=%d nn_same_object=%.4f chance=%.4f", name, scatter.dim,
      static_cast<int>(scatter.groups.size()) - (scatter.groups.back().background ? 1 : 0),
      scatter.nn_same_object, scatter.chance);
  const std::string json = flags.String("json");
  if (!json.empty()) {
    FILE* file = std::fopen(json.c_str(), "w");
    if (!file) return absl::PermissionDeniedError(absl::StrCat("cannot write ", json));
    std::fprintf(file,
                 "{\"model\": \"%s\", \"dim\": %d, \"nn_same_object\": %.4f, \"chance\": %.4f, "
                 "\"groups\": [",
                 name.c_str(), scatter.dim, scatter.nn_same_object, scatter.chance);
    for (size_t g = 0; g < scatter.groups.size(); ++g) {
      std::fprintf(file, "%s{\"label\": \"%s\", \"pixels\": %d, \"background\": %s}", g ? ", " : "",
                   scatter.groups[g].label.c_str(), scatter.groups[g].descriptors.rows,
                   scatter.groups[g].background ? "true" : "false");
    }
    std::fprintf(file, "]}\n");
    std::fclose(file);
  }
  std::printf("%s\n", result.c_str());
  return absl::OkStatus();
}

}  // namespace

Command ScatterCommand() {
  const eval::ScatterOptions defaults;
  return {
      "scatter", "--model M --scenes A,B,C | --scenes-root DIR",
      "each object's place in descriptor space (single-object scenes)",
      WithSceneListFlags(
          {{"model", "FILE", "", "model weights (model.pt of a trained model folder), required"},
           {"frames", "N", absl::StrCat(defaults.frames_per_scene), "frames per scene"},
           {"pixels", "N", absl::StrCat(defaults.pixels_per_object), "pixels per object"},
           {"background", "N", absl::StrCat(defaults.background_pixels),
            "background pixels, a group of their own (0: none)"},
           {"seed", "N", absl::StrCat(defaults.seed), "sampling seed"},
           {"out", "PNG", "none", "draw the scatter to PNG"},
           {"json", "FILE", "none", "also write the groups and the agreement as JSON to FILE"},
           {"title", "TEXT", "MODEL: descriptors of each object", "title of the --out picture"}}),
      ScatterFromFlags};
}

}  // namespace don::tools
