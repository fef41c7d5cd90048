// `don keypoints`: the cross-instance keypoints of the object library, drawn on renders.
//
//   don keypoints [--objects A,B | --category shoe] --out DIR [--deformation S] [--seed N]
//
// For each object (default: every object with keypoint definitions; deformed with strength S
// when given) it writes DIR/<object>.png, the object rendered from four sides with its keypoints
// drawn (core/sim/keypoint_sheet.h), and prints each keypoint's rest point in O. This is how the
// definitions in core/sim/keypoints.cc were checked by eye.

#include <cstdio>
#include <filesystem>
#include <random>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "core/common/status_macros.h"
#include "core/scene/scene_log.h"
#include "core/sim/keypoint_sheet.h"
#include "core/sim/keypoints.h"
#include "core/sim/object_library.h"
#include "tools/commands.h"
#include "tools/flags.h"

namespace don::tools {
namespace fs = std::filesystem;
namespace {

absl::Status DrawKeypoints(const Flags& flags) {
  const fs::path out = flags.String("out");
  if (out.empty()) return absl::InvalidArgumentError("--out DIR is required");
  DON_ASSIGN_OR_RETURN(const double deformation, flags.Double("deformation", 0.0, 0.0, 1.0));
  DON_ASSIGN_OR_RETURN(const int seed, flags.Int("seed", 1, 0, 1 << 30));
  DON_ASSIGN_OR_RETURN(sim::ObjectLibrary library, sim::ObjectLibrary::Create());
  std::vector<std::string> names = flags.List("objects");
  const std::string category = flags.String("category");
  if (names.empty()) {
    for (const std::string& name : sim::ObjectsWithKeypoints()) {
      auto model = library.Load(name);
      if (model.ok() && (category.empty() || (*model)->category == category)) {
        names.push_back(name);
      }
    }
  }
  if (names.empty()) return absl::InvalidArgumentError("no objects with keypoints selected");
  std::error_code error;
  fs::create_directories(out, error);
  if (error) return absl::PermissionDeniedError(absl::StrCat("cannot create ", out.string()));
  std::mt19937 rng(static_cast<uint32_t>(seed));
  for (const std::string& name : names) {
    DON_ASSIGN_OR_RETURN(auto model, library.Load(name));
    std::vector<sim::ObjectKeypoint> keypoints;  // none: only the axes are drawn
    if (sim::HasKeypoints(name)) {
      DON_ASSIGN_OR_RETURN(keypoints, sim::ComputeKeypoints(*model));
    }
    const Eigen::AlignedBox3f box = model->mesh.Bounds();
    sim::Deformation deform;
    if (deformation > 0) {
      deform = sim::Deformation::Random(deformation, box.sizes().head<2>().maxCoeff(), &rng);
    }
    std::printf("%s (%s, box %.3f x %.3f x %.3f m, %s):\n", name.c_str(), model->category.c_str(),
                box.sizes().x(), box.sizes().y(), box.sizes().z(), deform.DebugString().c_str());
    for (const auto& k : keypoints) {
      std::printf("  %-14s vertex %6d  p_O = (%+.3f, %+.3f, %+.3f)\n", k.name.c_str(),
                  k.vertex_index, k.p_O.x(), k.p_O.y(), k.p_O.z());
    }
    DON_ASSIGN_OR_RETURN(cv::Mat sheet_rgb, sim::DrawKeypointSheet(model, keypoints, deform));
    const fs::path path = out / (name + ".png");
    DON_RETURN_IF_ERROR(scene::WriteImage(path, sheet_rgb));
    std::printf("  wrote %s\n", path.c_str());
  }
  return absl::OkStatus();
}

}  // namespace

Command KeypointsCommand() {
  return {"keypoints",
          "--out DIR",
          "draw the objects' cross-instance keypoints on renders from four sides",
          {{"objects", "A,B", "every object with keypoints", "objects to draw"},
           {"category", "C", "all", "only objects of this category"},
           {"out", "DIR", "", "output folder, one OBJECT.png each (required)"},
           {"deformation", "S", "0", "deform each object with this strength, 0 .. 1"},
           {"seed", "N", "1", "seed of the deformations"}},
          DrawKeypoints};
}

}  // namespace don::tools
