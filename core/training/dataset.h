#pragma once
// The training data of Dense Object Nets: processed scenes (RGB, depth rendered from the
// reconstruction, object masks, camera poses — all of it what a real robot and the fusion
// pipeline give; never simulator ground truth), frame pairs, and frames decoded at the training
// resolution and cached in memory.
//
// Frame pairs are two frames of one scene whose cameras are at least `min_pair_distance_m`
// apart (paper: 0.2 m), so that matches span real viewpoint change.
//
// Thread-safety: Load() may be called from several threads (the cache is guarded).

#include <filesystem>
#include <map>
#include <memory>
#include <mutex>
#include <random>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "core/geometry/camera.h"
#include "core/scene/scene_log.h"
#include "core/training/correspondence_finder.h"

namespace don::training {

struct DatasetOptions {
  int image_width = 320;  ///< training resolution (the scene's images are resized to it)
  int image_height = 240;
  double min_pair_distance_m = 0.2;
  /// Cache decoded frames in memory (about 0.5 MB per 320x240 frame).
  bool cache_frames = true;
  /// The object label of each scene, in the order of the scene folders (for cross-object and
  /// synthetic multi-object pairs). Empty: each scene's scene_info.yaml (scene/scene_log.h),
  /// and no label for scenes without one.
  std::vector<std::string> scene_labels;
};

/// One frame at the training resolution.
struct TrainingFrame {
  int scene = 0;  ///< index into the dataset's scenes
  int index = 0;  ///< frame index in the scene log
  cv::Mat rgb;    ///< CV_8UC3 RGB
  FrameGeometry geometry;  ///< scaled camera, X_WC, rendered depth (mm), mask (0/1)
};

struct FramePair {
  int scene = 0;
  int index_a = 0, index_b = 0;
};

class TrainingDataset {
 public:
  /// Opens processed scenes. Fails, naming the scene, when one has no frames, no masks or no
  /// rendered depth for its frames, images of another size than the first scene's, or no pair
  /// of frames at least min_pair_distance_m apart.
  static absl::StatusOr<std::unique_ptr<TrainingDataset>> Open(
      const std::vector<std::filesystem::path>& scene_dirs, const DatasetOptions& options);

  int num_scenes() const { return static_cast<int>(scenes_.size()); }
  const scene::SceneLog& scene(int i) const { return scenes_[i]; }
  /// Frames of scene i usable for training (with images, mask and rendered depth).
  const std::vector<int>& frames(int scene) const { return usable_[scene]; }
  const DatasetOptions& options() const { return options_; }
  /// The camera at the training resolution.
  const geometry::PinholeCamera& camera() const { return camera_; }

  /// A random pair of frames of one random scene, at least min_pair_distance_m apart.
  FramePair SamplePair(std::mt19937* rng) const;
  /// A random frame of a scene other than `not_scene` (for cross-scene / cross-object pairs);
  /// returns scene -1 when the dataset has one scene.
  std::pair<int, int> SampleFrameOfOtherScene(int not_scene, std::mt19937* rng) const;

  /// Object labels of scene i (empty when unknown).
  const std::vector<std::string>& object_labels(int scene) const { return labels_[scene]; }
  /// A random frame of a scene whose labelled objects are all different from those of `scene`
  /// (both labelled); scene -1 when there is none.
  std::pair<int, int> SampleFrameWithOtherObjects(int scene, std::mt19937* rng) const;
  /// Whether some scene has a scene with other objects to pair with (cross-object pairs).
  bool HasCrossObjectPairs() const;

  absl::StatusOr<std::shared_ptr<const TrainingFrame>> Load(int scene, int index) const;

 private:
  TrainingDataset(const DatasetOptions& options, std::vector<scene::SceneLog> scenes,
                  std::vector<std::vector<int>> usable, geometry::PinholeCamera camera);

  DatasetOptions options_;
  std::vector<scene::SceneLog> scenes_;
  std::vector<std::vector<int>> usable_;
  // Per scene, for each usable frame position, the positions of partner frames far enough away.
  std::vector<std::vector<std::vector<int>>> partners_;
  std::vector<int> scenes_with_pairs_;
  std::vector<std::vector<std::string>> labels_;
  std::vector<std::vector<int>> other_object_scenes_;  // per scene: scenes with disjoint labels
  geometry::PinholeCamera camera_;
  mutable std::mutex mutex_;
  mutable std::map<std::pair<int, int>, std::shared_ptr<const TrainingFrame>> cache_;
};

}  // namespace don::training
