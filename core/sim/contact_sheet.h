#pragma once
// A contact sheet of a collected scene, for a quick look at what a scan captured: for up to four
// frames spread over the log, one row of three 320x240 tiles,
//   RGB | raw sensor depth on a colour map (0.3 m .. 1.2 m, TURBO; no measurement black) |
//   RGB with the simulator's ground-truth object mask overlaid in red.
// Reads the scene log's images and the ground truth that sim::WriteGroundTruthFrame wrote
// (<scene>/ground_truth/), so it applies to simulated scenes only. Writes an RGB PNG.
// Thread-safe (reads files, writes one).

#include <filesystem>

#include "absl/status/status.h"
#include "core/scene/scene_log.h"

namespace don::sim {

/// FAILED_PRECONDITION if the log has no frames; NOT_FOUND / DATA_LOSS from reading a frame or
/// its ground truth; the write's status otherwise.
absl::Status WriteContactSheet(const scene::SceneLog& log, const std::filesystem::path& path);

}  // namespace don::sim
