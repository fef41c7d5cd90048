#include "core/training/dataset.h"

#include <algorithm>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/common/status_macros.h"
#include "opencv2/imgproc.hpp"

namespace don::training {

TrainingDataset::TrainingDataset(const DatasetOptions& options,
                                 std::vector<scene::SceneLog> scenes,
                                 std::vector<std::vector<int>> usable,
                                 geometry::PinholeCamera camera)
    : options_(options),
      scenes_(std::move(scenes)),
      usable_(std::move(usable)),
      camera_(std::move(camera)) {}

absl::StatusOr<std::unique_ptr<TrainingDataset>> TrainingDataset::Open(
    const std::vector<std::filesystem::path>& scene_dirs, const DatasetOptions& options) {
  if (scene_dirs.empty()) return absl::InvalidArgumentError("no training scenes given");
  if (options.image_width <= 0 || options.image_height <= 0) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "training resolution %dx%d is not positive", options.image_width, options.image_height));
  }
  if (!options.scene_labels.empty() && options.scene_labels.size() != scene_dirs.size()) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "%d scene labels given for %d scenes; give one label per scene",
        options.scene_labels.size(), scene_dirs.size()));
  }
  std::vector<scene::SceneLog> scenes;
  std::vector<std::vector<int>> usable;
  std::vector<std::vector<std::string>> labels;
  for (const auto& dir : scene_dirs) {
    auto log = scene::SceneLog::Open(dir);
    if (!log.ok()) {
      return absl::Status(log.status().code(),
                          absl::StrCat("scene ", dir.string(), ": ", log.status().message()));
    }
    const auto& first_camera = scenes.empty() ? log->camera() : scenes.front().camera();
    if (log->camera().width() != first_camera.width() ||
        log->camera().height() != first_camera.height()) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "scene %s has %dx%d images but scene %s has %dx%d; train on scenes of one camera size",
          dir.string(), log->camera().width(), log->camera().height(),
          scenes.front().scene_dir().string(), first_camera.width(), first_camera.height()));
    }
    std::vector<int> frames;
    int without_mask = 0, without_depth = 0;
    for (int index : log->FrameIndices()) {
      if (!log->HasImages(index)) continue;
      const bool mask = log->HasMask(index), depth = log->HasRenderedDepth(index);
      without_mask += !mask;
      without_depth += !depth;
      if (mask && depth) frames.push_back(index);
    }
    if (frames.empty()) {
      return absl::FailedPreconditionError(absl::StrFormat(
          "scene %s has no frame usable for training (%d frames with images; %d lack a mask, "
          "%d lack rendered depth): run `don process` on it first",
          dir.string(), static_cast<int>(log->FrameIndices().size()), without_mask,
          without_depth));
    }
    if (options.scene_labels.empty()) {
      auto scene_labels = log->ReadObjectLabels();
      if (!scene_labels.ok()) return scene_labels.status();
      labels.push_back(std::move(*scene_labels));
    } else {
      labels.push_back({options.scene_labels[scenes.size()]});
    }
    scenes.push_back(std::move(*log));
    usable.push_back(std::move(frames));
  }
  const double scale = static_cast<double>(options.image_width) / scenes.front().camera().width();
  geometry::PinholeCamera camera = scenes.front().camera().Scaled(scale);
  if (camera.height() != options.image_height) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "training resolution %dx%d does not keep the %dx%d images' aspect ratio",
        options.image_width, options.image_height, scenes.front().camera().width(),
        scenes.front().camera().height()));
  }
  std::unique_ptr<TrainingDataset> dataset(
      new TrainingDataset(options, std::move(scenes), std::move(usable), camera));
  dataset->labels_ = std::move(labels);
  dataset->other_object_scenes_.resize(dataset->scenes_.size());
  for (size_t i = 0; i < dataset->scenes_.size(); ++i) {
    const auto& li = dataset->labels_[i];
    for (size_t j = 0; j < dataset->scenes_.size() && !li.empty(); ++j) {
      const auto& lj = dataset->labels_[j];
      bool disjoint = !lj.empty();
      for (const auto& label : lj)
        disjoint = disjoint && std::find(li.begin(), li.end(), label) == li.end();
      if (disjoint) dataset->other_object_scenes_[i].push_back(static_cast<int>(j));
    }
  }
  dataset->partners_.resize(dataset->scenes_.size());
  for (size_t s = 0; s < dataset->scenes_.size(); ++s) {
    const auto& frames = dataset->usable_[s];
    auto& partners = dataset->partners_[s];
    partners.resize(frames.size());
    bool any = false;
    for (size_t i = 0; i < frames.size(); ++i) {
      const auto X_WA = dataset->scenes_[s].X_WC(frames[i]).value();
      for (size_t j = 0; j < frames.size(); ++j) {
        const auto X_WB = dataset->scenes_[s].X_WC(frames[j]).value();
        if (geometry::TranslationBetween(X_WA, X_WB) >= options.min_pair_distance_m) {
          partners[i].push_back(static_cast<int>(j));
          any = true;
        }
      }
    }
    if (any) dataset->scenes_with_pairs_.push_back(static_cast<int>(s));
  }
  if (dataset->scenes_with_pairs_.empty()) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "no valid frame pair: in none of the %d scenes are two usable frames at least %.2f m "
        "apart (first scene: %s)",
        dataset->num_scenes(), options.min_pair_distance_m,
        dataset->scenes_.front().scene_dir().string()));
  }
  return dataset;
}

FramePair TrainingDataset::SamplePair(std::mt19937* rng) const {
  std::uniform_int_distribution<size_t> pick_scene(0, scenes_with_pairs_.size() - 1);
  const int s = scenes_with_pairs_[pick_scene(*rng)];
  const auto& frames = usable_[s];
  const auto& partners = partners_[s];
  while (true) {
    std::uniform_int_distribution<size_t> pick(0, frames.size() - 1);
    const size_t i = pick(*rng);
    if (partners[i].empty()) continue;
    std::uniform_int_distribution<size_t> pick_partner(0, partners[i].size() - 1);
    return {s, frames[i], frames[partners[i][pick_partner(*rng)]]};
  }
}

std::pair<int, int> TrainingDataset::SampleFrameOfOtherScene(int not_scene,
                                                             std::mt19937* rng) const {
  if (scenes_.size() < 2) return {-1, -1};
  std::uniform_int_distribution<int> pick_scene(0, num_scenes() - 2);
  int s = pick_scene(*rng);
  if (s >= not_scene) ++s;
  std::uniform_int_distribution<size_t> pick(0, usable_[s].size() - 1);
  return {s, usable_[s][pick(*rng)]};
}

std::pair<int, int> TrainingDataset::SampleFrameWithOtherObjects(int scene,
                                                                 std::mt19937* rng) const {
  if (scene < 0 || scene >= num_scenes() || other_object_scenes_[scene].empty()) return {-1, -1};
  const auto& others = other_object_scenes_[scene];
  std::uniform_int_distribution<size_t> pick_scene(0, others.size() - 1);
  const int s = others[pick_scene(*rng)];
  std::uniform_int_distribution<size_t> pick(0, usable_[s].size() - 1);
  return {s, usable_[s][pick(*rng)]};
}

bool TrainingDataset::HasCrossObjectPairs() const {
  for (const auto& others : other_object_scenes_)
    if (!others.empty()) return true;
  return false;
}

absl::StatusOr<std::shared_ptr<const TrainingFrame>> TrainingDataset::Load(int scene,
                                                                           int index) const {
  if (scene < 0 || scene >= num_scenes()) {
    return absl::InvalidArgumentError(absl::StrCat("no scene ", scene));
  }
  if (options_.cache_frames) {
    std::lock_guard<std::mutex> lock(mutex_);
    auto it = cache_.find({scene, index});
    if (it != cache_.end()) return it->second;
  }
  const scene::SceneLog& log = scenes_[scene];
  auto frame = std::make_shared<TrainingFrame>();
  frame->scene = scene;
  frame->index = index;
  DON_ASSIGN_OR_RETURN(cv::Mat rgb, log.ReadRgb(index));
  DON_ASSIGN_OR_RETURN(cv::Mat depth, log.ReadRenderedDepthMm(index));
  DON_ASSIGN_OR_RETURN(cv::Mat mask, log.ReadMask(index));
  const cv::Size size(options_.image_width, options_.image_height);
  if (rgb.size() != size) {
    cv::resize(rgb, frame->rgb, size, 0, 0, cv::INTER_AREA);
    cv::resize(depth, frame->geometry.depth_mm, size, 0, 0, cv::INTER_NEAREST);
    cv::resize(mask, frame->geometry.mask, size, 0, 0, cv::INTER_NEAREST);
  } else {
    frame->rgb = rgb;
    frame->geometry.depth_mm = depth;
    frame->geometry.mask = mask;
  }
  frame->geometry.camera = camera_;
  DON_ASSIGN_OR_RETURN(frame->geometry.X_WC, log.X_WC(index));
  std::shared_ptr<const TrainingFrame> result = frame;
  if (options_.cache_frames) {
    std::lock_guard<std::mutex> lock(mutex_);
    cache_[{scene, index}] = result;
  }
  return result;
}

}  // namespace don::training
