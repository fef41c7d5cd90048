#include "core/training/trainer.h"

#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <fstream>
#include <future>
#include <optional>
#include <sstream>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "core/common/allocator_policy.h"
#include "core/common/status_macros.h"
#include "core/model/descriptor_net.h"
#include "core/training/canonical_frame.h"
#include "core/training/compositing.h"
#include "core/training/crop_window.h"
#include "core/training/loss.h"
#include "core/training/thread_governor.h"
#include "opencv2/imgproc.hpp"

namespace don::training {
namespace fs = std::filesystem;

absl::Status ValidateTrainerOptions(const TrainerOptions& o) {
  if (o.scenes.empty()) return absl::InvalidArgumentError("no training scenes given");
  DON_RETURN_IF_ERROR(ValidateDistributedOptions(o.distributed));
  if (o.output_dir.empty() && o.distributed.rank == 0) {
    return absl::InvalidArgumentError("output_dir is empty");
  }
  if (o.steps <= 0) return absl::InvalidArgumentError(absl::StrCat("steps=", o.steps, " <= 0"));
  if (o.pairs_per_step <= 0 || o.pairs_per_step > 64) {
    return absl::InvalidArgumentError(
        absl::StrCat("pairs_per_step=", o.pairs_per_step, " outside [1, 64]"));
  }
  if (!(o.learning_rate > 0)) return absl::InvalidArgumentError("learning_rate must be > 0");
  if (o.matches_per_pair <= 0) return absl::InvalidArgumentError("matches_per_pair must be > 0");
  if (o.masked_nonmatches < 0 || o.background_nonmatches < 0) {
    return absl::InvalidArgumentError("non-match pool sizes must be >= 0");
  }
  if (o.checkpoint_every <= 0) return absl::InvalidArgumentError("checkpoint_every must be > 0");
  if ((o.crop_width == 0) != (o.crop_height == 0) || o.crop_width < 0 || o.crop_height < 0 ||
      o.crop_width > o.dataset.image_width || o.crop_height > o.dataset.image_height ||
      (o.crop_width > 0 && (o.crop_width < 16 || o.crop_height < 16))) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "crop %dx%d: give both crop_width and crop_height (0x0 = no crop), each at least 16 and "
        "at most the training resolution %dx%d",
        o.crop_width, o.crop_height, o.dataset.image_width, o.dataset.image_height));
  }
  for (double p : {o.cross_object_probability, o.synthetic_multi_object_probability,
                   o.cross_instance_probability}) {
    if (!(p >= 0 && p <= 1)) {
      return absl::InvalidArgumentError(absl::StrCat(
          "cross_object_probability, synthetic_multi_object_probability and "
          "cross_instance_probability must be in [0, 1] (got ", p, ")"));
    }
  }
  const double multi_object = o.cross_object_probability + o.synthetic_multi_object_probability +
                              o.cross_instance_probability;
  if (multi_object > 1.0 + 1e-9) {
    return absl::InvalidArgumentError(absl::StrCat(
        "cross_object_probability + synthetic_multi_object_probability + "
        "cross_instance_probability = ", multi_object, " exceeds 1"));
  }
  if (!(o.cross_instance_max_distance > 0 && o.cross_instance_max_distance <= 1)) {
    return absl::InvalidArgumentError(absl::StrCat("cross_instance_max_distance (",
                                                   o.cross_instance_max_distance,
                                                   ") must be in (0, 1]"));
  }
  if (o.cross_object_pixels <= 0) return absl::InvalidArgumentError("cross_object_pixels must be > 0");
  if (!(o.cross_object_margin > 0)) return absl::InvalidArgumentError("cross_object_margin must be > 0");
  DON_ASSIGN_OR_RETURN(LossType type, ParseLossType(o.loss.type));
  (void)type;
  return model::ValidateModelConfig(o.model);
}

void SetTrainingWidth(int width, TrainerOptions* o) {
  const int old_width = o->dataset.image_width;
  o->dataset.image_width = width;
  o->dataset.image_height = width * 3 / 4;
  if (o->crop_width <= 0 || old_width <= 0) return;
  const double scale = static_cast<double>(width) / old_width;
  const int crop_width = static_cast<int>(std::lround(o->crop_width * scale));
  const int crop_height = static_cast<int>(std::lround(o->crop_height * scale));
  if (crop_width < 16 || crop_height < 16) {
    o->crop_width = o->crop_height = 0;
  } else {
    o->crop_width = std::min(crop_width, o->dataset.image_width);
    o->crop_height = std::min(crop_height, o->dataset.image_height);
  }
}

namespace {

LossOptions ToLossOptions(const LossSettings& s) {
  LossOptions o;
  o.type = ParseLossType(s.type).value();
  o.masked_margin = s.masked_margin;
  o.background_margin = s.background_margin;
  o.hard_negative_scaling = s.hard_negative_scaling;
  o.use_background_nonmatches = s.use_background_nonmatches;
  o.temperature = s.temperature;
  o.ntxent_max_matches = s.ntxent_max_matches;
  o.local_negatives = s.local_negatives;
  o.local_radius_px = s.local_radius_px;
  o.exclusion_radius_px = s.exclusion_radius_px;
  return o;
}

// Background domain randomisation (paper §3.2): replace everything off the mask with a solid
// colour or a two-colour gradient, plus noise.
void RandomizeBackground(cv::Mat* rgb, const cv::Mat& mask, std::mt19937* rng) {
  std::uniform_real_distribution<float> unit(0.f, 1.f);
  const cv::Vec3f c1(255 * unit(*rng), 255 * unit(*rng), 255 * unit(*rng));
  const cv::Vec3f c2 = unit(*rng) < 0.5f
                           ? c1
                           : cv::Vec3f(255 * unit(*rng), 255 * unit(*rng), 255 * unit(*rng));
  const bool vertical = unit(*rng) < 0.5f;
  std::normal_distribution<float> noise(0.f, 12.f);
  for (int r = 0; r < rgb->rows; ++r) {
    cv::Vec3b* row = rgb->ptr<cv::Vec3b>(r);
    const uint8_t* m = mask.ptr<uint8_t>(r);
    for (int c = 0; c < rgb->cols; ++c) {
      if (m[c]) continue;
      const float t = vertical ? static_cast<float>(r) / rgb->rows : static_cast<float>(c) / rgb->cols;
      const cv::Vec3f colour = c1 * (1.f - t) + c2 * t;
      const float n = noise(*rng);
      row[c] = cv::Vec3b(cv::saturate_cast<uint8_t>(colour[0] + n),
                         cv::saturate_cast<uint8_t>(colour[1] + n),
                         cv::saturate_cast<uint8_t>(colour[2] + n));
    }
  }
}

// Photometric jitter standing in for a change of lighting: contrast, brightness, per-channel
// gain (colour of the light), gamma and a linear shading gradient in a random direction.
void JitterColour(cv::Mat* rgb, double amount, std::mt19937* rng) {
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  const double contrast = 1.0 + amount * unit(*rng);
  const double brightness = 255.0 * amount * 0.5 * unit(*rng);
  const double gamma = std::exp(amount * unit(*rng));
  double gain[3];
  for (double& g : gain) g = 1.0 + 0.5 * amount * unit(*rng);
  const double angle = M_PI * unit(*rng), slope = amount * unit(*rng);
  const double gx = std::cos(angle) * slope / rgb->cols, gy = std::sin(angle) * slope / rgb->rows;
  uint8_t table[256];
  for (int i = 0; i < 256; ++i)
    table[i] = cv::saturate_cast<uint8_t>(255.0 * std::pow(i / 255.0, gamma));
  const double cx = rgb->cols / 2.0, cy = rgb->rows / 2.0;
  for (int r = 0; r < rgb->rows; ++r) {
    cv::Vec3b* row = rgb->ptr<cv::Vec3b>(r);
    for (int c = 0; c < rgb->cols; ++c) {
      const double shade = 1.0 + gx * (c - cx) + gy * (r - cy);
      for (int k = 0; k < 3; ++k) {
        const double v = (table[row[c][k]] * contrast * gain[k] + brightness) * shade;
        row[c][k] = cv::saturate_cast<uint8_t>(v);
      }
    }
  }
}

// A synthetic pair from one frame: B = A resampled through a random similarity transform about
// the object plus a smooth random displacement field. map_x/map_y give, for every pixel of B,
// its source position in A; matches are B's object pixels whose source lands on A's object.
struct SyntheticWarp {
  cv::Mat map_x, map_y;  // CV_32FC1, B's size
};

SyntheticWarp RandomWarp(const cv::Mat& mask, const TrainerOptions& o, std::mt19937* rng) {
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  const int width = mask.cols, height = mask.rows;
  const cv::Moments m = cv::moments(mask, true);
  const cv::Point2d centre = m.m00 > 0 ? cv::Point2d(m.m10 / m.m00, m.m01 / m.m00)
                                       : cv::Point2d(width / 2.0, height / 2.0);
  const double angle = o.synthetic_max_rotation_deg * M_PI / 180.0 * unit(*rng);
  const double scale = std::exp(std::log(o.synthetic_max_scale) * unit(*rng));
  const cv::Point2d shift(0.1 * width * unit(*rng), 0.1 * height * unit(*rng));
  // Inverse map B -> A: p_A = centre + R(-angle) (p_B - centre - shift) / scale.
  const double c = std::cos(-angle) / scale, s = std::sin(-angle) / scale;
  // Smooth displacement: a coarse random grid upsampled bicubically.
  cv::Mat coarse_x(4, 4, CV_32FC1), coarse_y(4, 4, CV_32FC1);
  const double amplitude = o.synthetic_elastic_px * width;
  for (int i = 0; i < 16; ++i) {
    coarse_x.at<float>(i) = static_cast<float>(amplitude * unit(*rng));
    coarse_y.at<float>(i) = static_cast<float>(amplitude * unit(*rng));
  }
  cv::Mat dx, dy;
  cv::resize(coarse_x, dx, mask.size(), 0, 0, cv::INTER_CUBIC);
  cv::resize(coarse_y, dy, mask.size(), 0, 0, cv::INTER_CUBIC);
  SyntheticWarp warp;
  warp.map_x.create(mask.size(), CV_32FC1);
  warp.map_y.create(mask.size(), CV_32FC1);
  for (int v = 0; v < height; ++v) {
    float* mx = warp.map_x.ptr<float>(v);
    float* my = warp.map_y.ptr<float>(v);
    const float* ddx = dx.ptr<float>(v);
    const float* ddy = dy.ptr<float>(v);
    for (int u = 0; u < width; ++u) {
      const double x = u - centre.x - shift.x, y = v - centre.y - shift.y;
      mx[u] = static_cast<float>(centre.x + c * x - s * y + ddx[u]);
      my[u] = static_cast<float>(centre.y + s * x + c * y + ddy[u]);
    }
  }
  return warp;
}

torch::Tensor ToIndexTensor(const std::vector<int32_t>& flat, torch::Device device) {
  return torch::from_blob(const_cast<int32_t*>(flat.data()), {static_cast<int64_t>(flat.size())},
                          torch::kInt32)
      .to(device, torch::kInt64);
}

// Random pools of B's pixels on and off the mask.
void SamplePools(const cv::Mat& mask, int masked_count, int background_count, std::mt19937* rng,
                 std::vector<int32_t>* masked, std::vector<int32_t>* background) {
  std::vector<int32_t> on, off;
  for (int r = 0; r < mask.rows; ++r) {
    const uint8_t* m = mask.ptr<uint8_t>(r);
    for (int c = 0; c < mask.cols; ++c) (m[c] ? on : off).push_back(r * mask.cols + c);
  }
  auto pick = [&](std::vector<int32_t>& from, int count, std::vector<int32_t>* out) {
    out->clear();
    if (from.empty()) return;
    std::uniform_int_distribution<size_t> index(0, from.size() - 1);
    for (int i = 0; i < count; ++i) out->push_back(from[index(*rng)]);
  };
  pick(on, masked_count, masked);
  pick(off, background_count, background);
}

struct PreparedPair {
  cv::Mat rgb_a, rgb_b;
  bool rotate_a = false, rotate_b = false;
  std::vector<int32_t> matches_a, matches_b, masked_pool, background_pool;
  /// Cross-object pairs: no matches; object pixels of A and of B, all mutual non-matches.
  bool cross_object = false;
  bool synthetic_multi_object = false;
  bool cross_instance = false;
  std::vector<int32_t> object_a, object_b;
};

std::vector<int32_t> SampleOnMask(const cv::Mat& mask, int count, std::mt19937* rng) {
  std::vector<int32_t> on, picked;
  for (int r = 0; r < mask.rows; ++r) {
    const uint8_t* m = mask.ptr<uint8_t>(r);
    for (int c = 0; c < mask.cols; ++c)
      if (m[c]) on.push_back(r * mask.cols + c);
  }
  if (on.empty()) return picked;
  std::uniform_int_distribution<size_t> index(0, on.size() - 1);
  for (int i = 0; i < count; ++i) picked.push_back(on[index(*rng)]);
  return picked;
}

// Fewer matches than this left in a pair's crops: the pair is drawn again.
constexpr size_t kMinCropMatches = 50;

// Crops A and B to o.crop_width x o.crop_height windows over their masks (TrainerOptions) and
// keeps the supervision inside both: matches whose two pixels stay in, non-match pools and
// object pixels drawn again inside the window. The masks are cropped alike. place_a / place_b,
// when given, are the masks the windows are placed over instead (synthetic multi-object pairs:
// the object's own mask, not its union with the pasted one, whose box outgrows the window).
void CropPair(const TrainerOptions& o, std::mt19937* rng, cv::Mat* mask_a, cv::Mat* mask_b,
              PreparedPair* pair, const cv::Mat* place_a = nullptr,
              const cv::Mat* place_b = nullptr) {
  const int width = pair->rgb_a.cols;
  const cv::Size size(o.crop_width, o.crop_height);
  const cv::Rect ra = RandomWindowOverMask(place_a ? *place_a : *mask_a, size, rng);
  cv::Rect rb = RandomWindowOverMask(place_b ? *place_b : *mask_b, size, rng);
  std::vector<int32_t> kept_a, kept_b;
  const auto keep = [&](const cv::Rect& window_b) {
    kept_a.clear();
    kept_b.clear();
    for (size_t k = 0; k < pair->matches_a.size(); ++k) {
      const int32_t a = ToWindowIndex(pair->matches_a[k], width, ra);
      const int32_t b = ToWindowIndex(pair->matches_b[k], width, window_b);
      if (a < 0 || b < 0) continue;
      kept_a.push_back(a);
      kept_b.push_back(b);
    }
  };
  keep(rb);
  if (kept_a.size() < kMinCropMatches && !pair->matches_a.empty()) {
    // An object larger than the window: B's window, drawn on its own, shows another part of it
    // than A's. Centre it on the median of the matches of A's window instead, so that the pair
    // is not drawn again (pair after pair of a large object: the run failed after 20).
    std::vector<int> us, vs;
    for (size_t k = 0; k < pair->matches_a.size(); ++k) {
      if (ToWindowIndex(pair->matches_a[k], width, ra) < 0) continue;
      us.push_back(pair->matches_b[k] % width);
      vs.push_back(pair->matches_b[k] / width);
    }
    if (us.size() >= kMinCropMatches) {
      std::nth_element(us.begin(), us.begin() + us.size() / 2, us.end());
      std::nth_element(vs.begin(), vs.begin() + vs.size() / 2, vs.end());
      const cv::Rect centred(
          std::clamp(us[us.size() / 2] - size.width / 2, 0, pair->rgb_b.cols - size.width),
          std::clamp(vs[vs.size() / 2] - size.height / 2, 0, pair->rgb_b.rows - size.height),
          size.width, size.height);
      std::vector<int32_t> random_a = kept_a, random_b = kept_b;
      keep(centred);
      if (kept_a.size() > random_a.size()) {
        rb = centred;
      } else {
        kept_a = std::move(random_a);
        kept_b = std::move(random_b);
      }
    }
  }
  pair->matches_a = std::move(kept_a);
  pair->matches_b = std::move(kept_b);
  pair->rgb_a = pair->rgb_a(ra).clone();
  pair->rgb_b = pair->rgb_b(rb).clone();
  *mask_a = (*mask_a)(ra).clone();
  *mask_b = (*mask_b)(rb).clone();
  if (!pair->masked_pool.empty() || !pair->background_pool.empty()) {
    pair->masked_pool.clear();
    pair->background_pool.clear();
    SamplePools(*mask_b, o.masked_nonmatches, o.background_nonmatches, rng, &pair->masked_pool,
                &pair->background_pool);
  }
  if (!pair->object_a.empty()) pair->object_a = SampleOnMask(*mask_a, o.cross_object_pixels, rng);
  if (!pair->object_b.empty()) pair->object_b = SampleOnMask(*mask_b, o.cross_object_pixels, rng);
}

// Augmentation shared by the pair types: the crop (TrainerOptions::crop_width), background
// randomisation outside each image's mask, colour jitter, and 180-degree rotations (the pixel
// indices follow).
void Augment(cv::Mat mask_a, cv::Mat mask_b, const TrainerOptions& o, std::mt19937* rng,
             PreparedPair* pair, const cv::Mat* place_a = nullptr,
             const cv::Mat* place_b = nullptr) {
  if (o.crop_width > 0) CropPair(o, rng, &mask_a, &mask_b, pair, place_a, place_b);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  if (unit(*rng) < o.background_randomization_probability)
    RandomizeBackground(&pair->rgb_a, mask_a, rng);
  if (unit(*rng) < o.background_randomization_probability)
    RandomizeBackground(&pair->rgb_b, mask_b, rng);
  if (o.colour_jitter > 0) {
    JitterColour(&pair->rgb_a, o.colour_jitter, rng);
    JitterColour(&pair->rgb_b, o.colour_jitter, rng);
  }
  pair->rotate_a = unit(*rng) < o.rotation_probability;
  pair->rotate_b = unit(*rng) < o.rotation_probability;
  // A 180-degree rotation maps flat index i to H*W - 1 - i.
  const int32_t last = pair->rgb_a.rows * pair->rgb_a.cols - 1;
  if (pair->rotate_a) {
    cv::rotate(pair->rgb_a, pair->rgb_a, cv::ROTATE_180);
    for (auto* list : {&pair->matches_a, &pair->object_a})
      for (auto& i : *list) i = last - i;
  }
  if (pair->rotate_b) {
    cv::rotate(pair->rgb_b, pair->rgb_b, cv::ROTATE_180);
    for (auto* list : {&pair->matches_b, &pair->masked_pool, &pair->background_pool,
                       &pair->object_b})
      for (auto& i : *list) i = last - i;
  }
}

// A frame A of a random within-scene pair's scene and a frame B of a scene whose labelled objects
// differ (cross-object and cross-instance pairs); nullopt when A's scene has no such partner.
struct CrossScenePair {
  std::shared_ptr<const TrainingFrame> a, b;
  int scene_a = 0, scene_b = 0;
};

absl::StatusOr<std::optional<CrossScenePair>> SampleCrossScenePair(const TrainingDataset& dataset,
                                                                   std::mt19937* rng) {
  const FramePair pair = dataset.SamplePair(rng);
  const auto [scene_b, index_b] = dataset.SampleFrameWithOtherObjects(pair.scene, rng);
  if (scene_b < 0) return std::nullopt;
  CrossScenePair frames;
  DON_ASSIGN_OR_RETURN(frames.a, dataset.Load(pair.scene, pair.index_a));
  DON_ASSIGN_OR_RETURN(frames.b, dataset.Load(scene_b, index_b));
  frames.scene_a = pair.scene;
  frames.scene_b = scene_b;
  return frames;
}

// A pair synthesised from one frame (TrainerOptions::synthetic_pair_probability): B is A warped
// by RandomWarp, the matches exact by construction. nullopt when 20 draws in a row kept fewer
// than 50 matches.
absl::StatusOr<std::optional<PreparedPair>> PrepareSyntheticPair(const TrainingDataset& dataset,
                                                                 const TrainerOptions& o,
                                                                 std::mt19937* rng) {
  std::uniform_real_distribution<double> chance(0.0, 1.0);
  for (int attempt = 0; attempt < 20; ++attempt) {
    const FramePair pair = dataset.SamplePair(rng);
    DON_ASSIGN_OR_RETURN(auto a, dataset.Load(pair.scene, pair.index_a));
    const cv::Mat& mask_a = a->geometry.mask;
    const SyntheticWarp warp = RandomWarp(mask_a, o, rng);
    PreparedPair prepared;
    prepared.rgb_a = a->rgb.clone();
    cv::remap(a->rgb, prepared.rgb_b, warp.map_x, warp.map_y, cv::INTER_LINEAR,
              cv::BORDER_REFLECT101);
    cv::Mat mask_b;
    cv::remap(mask_a, mask_b, warp.map_x, warp.map_y, cv::INTER_NEAREST, cv::BORDER_CONSTANT,
              cv::Scalar(0));
    std::vector<int32_t> on_b;
    for (int v = 0; v < mask_b.rows; ++v) {
      const uint8_t* m = mask_b.ptr<uint8_t>(v);
      for (int u = 0; u < mask_b.cols; ++u)
        if (m[u]) on_b.push_back(v * mask_b.cols + u);
    }
    if (on_b.size() < 50) continue;
    std::shuffle(on_b.begin(), on_b.end(), *rng);
    const int width = mask_b.cols, height = mask_b.rows;
    for (size_t k = 0; k < on_b.size() &&
                       static_cast<int>(prepared.matches_b.size()) < o.matches_per_pair;
         ++k) {
      const int u = on_b[k] % width, v = on_b[k] / width;
      const int ua = static_cast<int>(std::lround(warp.map_x.at<float>(v, u)));
      const int va = static_cast<int>(std::lround(warp.map_y.at<float>(v, u)));
      if (ua < 0 || va < 0 || ua >= width || va >= height || !mask_a.at<uint8_t>(va, ua)) continue;
      prepared.matches_a.push_back(va * width + ua);
      prepared.matches_b.push_back(on_b[k]);
    }
    if (prepared.matches_a.size() < 50) continue;
    SamplePools(mask_b, o.masked_nonmatches, o.background_nonmatches, rng,
                &prepared.masked_pool, &prepared.background_pool);
    cv::Mat window_mask_a = mask_a;
    if (o.crop_width > 0) {
      CropPair(o, rng, &window_mask_a, &mask_b, &prepared);
      if (prepared.matches_a.size() < 50) continue;
    }
    if (chance(*rng) < o.background_randomization_probability)
      RandomizeBackground(&prepared.rgb_a, window_mask_a, rng);
    if (chance(*rng) < o.background_randomization_probability)
      RandomizeBackground(&prepared.rgb_b, mask_b, rng);
    const double jitter = std::max(o.colour_jitter, 0.2);
    JitterColour(&prepared.rgb_a, jitter, rng);
    JitterColour(&prepared.rgb_b, jitter, rng);
    return prepared;
  }
  return std::nullopt;
}

absl::StatusOr<PreparedPair> PreparePair(const TrainingDataset& dataset, const TrainerOptions& o,
                                         const std::vector<CanonicalFrame>& canonical,
                                         std::mt19937* rng) {
  CorrespondenceOptions correspondence;
  correspondence.max_samples = o.matches_per_pair;
  correspondence.sample_on_mask = o.sample_matches_on_mask;
  std::uniform_real_distribution<double> chance(0.0, 1.0);
  if (o.synthetic_pair_probability > 0 && chance(*rng) < o.synthetic_pair_probability) {
    DON_ASSIGN_OR_RETURN(std::optional<PreparedPair> synthetic,
                         PrepareSyntheticPair(dataset, o, rng));
    if (synthetic) return *std::move(synthetic);
  }
  if (o.cross_object_probability > 0 && chance(*rng) < o.cross_object_probability) {
    for (int attempt = 0; attempt < 20; ++attempt) {
      DON_ASSIGN_OR_RETURN(const std::optional<CrossScenePair> frames,
                           SampleCrossScenePair(dataset, rng));
      if (!frames) continue;
      const auto& [a, b, scene_a, scene_b] = *frames;
      PreparedPair prepared;
      prepared.cross_object = true;
      prepared.object_a = SampleOnMask(a->geometry.mask, o.cross_object_pixels, rng);
      prepared.object_b = SampleOnMask(b->geometry.mask, o.cross_object_pixels, rng);
      if (prepared.object_a.empty() || prepared.object_b.empty()) continue;
      prepared.rgb_a = a->rgb.clone();
      prepared.rgb_b = b->rgb.clone();
      Augment(a->geometry.mask, b->geometry.mask, o, rng, &prepared);
      return prepared;
    }
    return absl::FailedPreconditionError(
        "20 cross-object pairs in a row had an empty object mask or no scene with other objects");
  }
  if (o.cross_instance_probability > 0 &&
      chance(*rng) * (1.0 - o.cross_object_probability) < o.cross_instance_probability) {
    // (Scaled so that cross_instance_probability is the share of all pairs.)
    for (int attempt = 0; attempt < 20; ++attempt) {
      DON_ASSIGN_OR_RETURN(const std::optional<CrossScenePair> frames,
                           SampleCrossScenePair(dataset, rng));
      if (!frames) continue;
      const auto& [a, b, scene_a, scene_b] = *frames;
      DON_ASSIGN_OR_RETURN(
          Correspondences matches,
          FindCanonicalCorrespondences(a->geometry, canonical[scene_a], b->geometry,
                                       canonical[scene_b], o.matches_per_pair,
                                       o.cross_instance_max_distance, rng));
      if (matches.size() < 50) continue;
      PreparedPair prepared;
      prepared.cross_instance = true;
      prepared.rgb_a = a->rgb.clone();
      prepared.rgb_b = b->rgb.clone();
      prepared.matches_a = std::move(matches.flat_a);
      prepared.matches_b = std::move(matches.flat_b);
      SamplePools(b->geometry.mask, o.masked_nonmatches, o.background_nonmatches, rng,
                  &prepared.masked_pool, &prepared.background_pool);
      Augment(a->geometry.mask, b->geometry.mask, o, rng, &prepared);
      if (prepared.matches_a.size() < 50) continue;  // the crop left too few
      return prepared;
    }
    return absl::FailedPreconditionError(
        "20 cross-instance pairs in a row had fewer than 50 matches in canonical coordinates "
        "or no scene with other objects");
  }
  const bool synthetic_multi = o.synthetic_multi_object_probability > 0 &&
                               chance(*rng) < o.synthetic_multi_object_probability;
  for (int attempt = 0; attempt < 20; ++attempt) {
    const FramePair pair = dataset.SamplePair(rng);
    DON_ASSIGN_OR_RETURN(auto a, dataset.Load(pair.scene, pair.index_a));
    DON_ASSIGN_OR_RETURN(auto b, dataset.Load(pair.scene, pair.index_b));
    DON_ASSIGN_OR_RETURN(Correspondences matches,
                         FindCorrespondences(a->geometry, b->geometry, correspondence, rng));
    if (matches.size() < 50) continue;  // little overlap: draw another pair
    PreparedPair prepared;
    prepared.rgb_a = a->rgb.clone();
    prepared.rgb_b = b->rgb.clone();
    cv::Mat mask_a = a->geometry.mask, mask_b = b->geometry.mask;
    if (synthetic_multi) {
      // Paste another object (two frames of one scene with other objects) into A and B, and
      // drop the matches it hides in either image.
      const auto [scene_c, index_c] = dataset.SampleFrameWithOtherObjects(pair.scene, rng);
      if (scene_c < 0) continue;
      const auto& frames_c = dataset.frames(scene_c);
      std::uniform_int_distribution<size_t> pick(0, frames_c.size() - 1);
      DON_ASSIGN_OR_RETURN(auto c, dataset.Load(scene_c, index_c));
      DON_ASSIGN_OR_RETURN(auto c2, dataset.Load(scene_c, frames_c[pick(*rng)]));
      const PastedObject pasted_a =
          PasteObjectNear(c->rgb, c->geometry.mask, mask_a, rng, &prepared.rgb_a);
      const PastedObject pasted_b =
          PasteObjectNear(c2->rgb, c2->geometry.mask, mask_b, rng, &prepared.rgb_b);
      DropOccludedMatches(pasted_a.mask, pasted_b.mask, &matches.flat_a, &matches.flat_b);
      if (matches.flat_a.size() < 50) continue;
      mask_a = (mask_a != 0) | (pasted_a.mask != 0);
      mask_b = (mask_b != 0) | (pasted_b.mask != 0);
      prepared.synthetic_multi_object = true;
    }
    prepared.matches_a = std::move(matches.flat_a);
    prepared.matches_b = std::move(matches.flat_b);
    SamplePools(mask_b, o.masked_nonmatches, o.background_nonmatches, rng,
                &prepared.masked_pool, &prepared.background_pool);
    // The windows go over the frames' own objects (a pasted object may have joined the masks).
    Augment(mask_a, mask_b, o, rng, &prepared, &a->geometry.mask, &b->geometry.mask);
    if (prepared.matches_a.size() < 50) continue;  // the crop left too few
    return prepared;
  }
  return absl::FailedPreconditionError(
      "20 sampled frame pairs in a row had fewer than 50 correspondences: the scenes' frames "
      "barely overlap or their rendered depth / masks are empty");
}

struct Checkpoint {
  int step = 0;
  std::string log;  // CSV lines so far
};

absl::Status WriteText(const fs::path& path, const std::string& text) {
  std::ofstream out(path, std::ios::trunc);
  out << text;
  if (!out) return absl::DataLossError(absl::StrCat("cannot write ", path.string()));
  return absl::OkStatus();
}

std::string ReadText(const fs::path& path) {
  std::ifstream in(path);
  std::stringstream buffer;
  buffer << in.rdbuf();
  return buffer.str();
}

// Writes the checkpoint folder atomically: build checkpoint.new, then swap it in.
absl::Status SaveCheckpoint(const fs::path& output_dir, model::DescriptorNet& net,
                            torch::optim::Adam& optimizer, const Checkpoint& checkpoint) {
  const fs::path fresh = output_dir / "checkpoint.new", current = output_dir / "checkpoint",
                 old = output_dir / "checkpoint.old";
  std::error_code error;
  fs::remove_all(fresh, error);
  fs::create_directories(fresh, error);
  if (error) return absl::PermissionDeniedError(absl::StrCat("cannot create ", fresh.string()));
  DON_RETURN_IF_ERROR(model::SaveDescriptorNet(net, (fresh / "model.pt").string()));
  try {
    torch::save(optimizer, (fresh / "optimizer.pt").string());
  } catch (const c10::Error& e) {
    return absl::InternalError(absl::StrCat("cannot save optimizer state: ", e.what_without_backtrace()));
  }
  DON_RETURN_IF_ERROR(WriteText(fresh / "log.csv", checkpoint.log));
  DON_RETURN_IF_ERROR(WriteText(fresh / "step", absl::StrCat(checkpoint.step, "\n")));
  fs::remove_all(old, error);
  if (fs::exists(current)) fs::rename(current, old, error);
  fs::rename(fresh, current, error);
  if (error) return absl::InternalError(absl::StrCat("cannot move checkpoint into place: ", error.message()));
  fs::remove_all(old, error);
  return absl::OkStatus();
}

// The newest complete checkpoint folder, if any (a crash between the renames leaves .old).
fs::path FindCheckpoint(const fs::path& output_dir) {
  for (const char* name : {"checkpoint", "checkpoint.old"}) {
    const fs::path dir = output_dir / name;
    if (fs::exists(dir / "step") && fs::exists(dir / "model.pt") && fs::exists(dir / "optimizer.pt"))
      return dir;
  }
  return {};
}

torch::Tensor BatchImages(const std::vector<PreparedPair>& pairs) {
  std::vector<torch::Tensor> images;
  for (const auto& pair : pairs) {
    for (const cv::Mat* rgb : {&pair.rgb_a, &pair.rgb_b}) {
      images.push_back(
          torch::from_blob(rgb->data, {rgb->rows, rgb->cols, 3}, torch::kUInt8).clone());
    }
  }
  return torch::stack(images);  // 2P x H x W x 3
}

std::string ConfigYaml(const TrainerOptions& o, int steps_done) {
  std::string scenes;
  for (const auto& s : o.scenes) absl::StrAppend(&scenes, "  - ", s.string(), "\n");
  return absl::StrFormat(
      "backbone: %s\ndecoder: %s\ndescriptor_dim: %d\nnormalize_descriptors: %s\nimage_width: %d\n"
      "image_height: %d\nprecision: %s\nloss: %s\nhard_negative_scaling: %s\nmasked_margin: %g\n"
      "background_margin: %g\ntemperature: %g\nsteps: %d\npairs_per_step: %d\n"
      "learning_rate: %g\nmatches_per_pair: %d\nmasked_nonmatches: %d\n"
      "background_nonmatches: %d\nsample_matches_on_mask: %s\ncross_object_probability: %g\n"
      "synthetic_multi_object_probability: %g\ncross_object_margin: %g\n"
      "cross_instance_probability: %g\ncross_instance_max_distance: %g\ncrop_width: %d\n"
      "crop_height: %d\nseed: %d\ninitial_weights: %s\n"
      "scenes:\n%s",
      model::BackboneName(o.model.backbone), model::DecoderName(o.model.decoder),
      o.model.descriptor_dim,
      o.model.normalize_descriptors ? "true" : "false", o.dataset.image_width,
      o.dataset.image_height,
      model::PrecisionName(model::EffectivePrecision(o.model.precision, o.model.device)),
      o.loss.type, o.loss.hard_negative_scaling ? "true" : "false",
      o.loss.masked_margin, o.loss.background_margin, o.loss.temperature, steps_done,
      o.pairs_per_step, o.learning_rate, o.matches_per_pair, o.masked_nonmatches,
      o.background_nonmatches, o.sample_matches_on_mask ? "true" : "false",
      o.cross_object_probability, o.synthetic_multi_object_probability, o.cross_object_margin,
      o.cross_instance_probability, o.cross_instance_max_distance, o.crop_width, o.crop_height,
      static_cast<int>(o.seed), o.initial_weights.empty() ? "none" : o.initial_weights,
      scenes);
}

// Each scene's canonical object frame (cross-instance pairs), for inspection.
std::string CanonicalFramesYaml(const TrainingDataset& dataset,
                                const SceneCanonicalFrames& canonical) {
  std::string text =
      "# Canonical object frames of the scenes (core/training/canonical_frame.h), aligned to the\n"
      "# first scene's: axes are rows of R_KW; chamfer is the normalised distance to scene 0.\n"
      "scenes:\n";
  for (int s = 0; s < dataset.num_scenes(); ++s) {
    const CanonicalFrame& f = canonical.frames[s];
    absl::StrAppendFormat(
        &text,
        "  - scene: %s\n    x_K: [%.4f, %.4f, %.4f]\n    y_K: [%.4f, %.4f, %.4f]\n"
        "    origin_W: [%.4f, %.4f, %.4f]\n    extent_m: [%.4f, %.4f, %.4f]\n"
        "    points: %d\n    chamfer: %.4f\n",
        dataset.scene(s).scene_dir().string(), f.R_KW(0, 0), f.R_KW(0, 1), f.R_KW(0, 2),
        f.R_KW(1, 0), f.R_KW(1, 1), f.R_KW(1, 2), f.origin_W.x(), f.origin_W.y(), f.origin_W.z(),
        f.extent.x(), f.extent.y(), f.extent.z(), canonical.points[s], canonical.chamfer[s]);
  }
  return text;
}

// Distances between descriptors of true matches on held-out pairs, for a match threshold.
absl::Status WriteDescriptorStats(model::DescriptorNet& net, const TrainingDataset& dataset,
                                  const TrainerOptions& o, torch::Device device,
                                  const fs::path& path) {
  torch::NoGradGuard no_grad;
  net->eval();
  std::mt19937 rng(static_cast<uint32_t>(o.seed) + 7919u);
  std::vector<float> match_distances, nonmatch_distances;
  TrainerOptions clean = o;
  clean.rotation_probability = 0;
  clean.background_randomization_probability = 0;
  clean.colour_jitter = 0;
  clean.matches_per_pair = 500;
  clean.cross_object_probability = 0;
  clean.synthetic_multi_object_probability = 0;
  clean.cross_instance_probability = 0;
  clean.crop_width = clean.crop_height = 0;  // whole images, as the model describes them
  for (int i = 0; i < 8; ++i) {
    auto pair = PreparePair(dataset, clean, {}, &rng);
    if (!pair.ok()) continue;
    const torch::Tensor images = net->NormalizeImages(BatchImages({*pair}).to(device));
    const torch::Tensor d = net->forward(images);
    const int64_t dim = d.size(1);
    const torch::Tensor fa = d[0].reshape({dim, -1}), fb = d[1].reshape({dim, -1});
    const torch::Tensor a = fa.index_select(1, ToIndexTensor(pair->matches_a, device));
    const torch::Tensor b = fb.index_select(1, ToIndexTensor(pair->matches_b, device));
    const torch::Tensor matched = (a - b).norm(2, 0).to(torch::kCPU);
    const torch::Tensor shuffled = b.index_select(
        1, torch::randperm(b.size(1)).to(device));
    const torch::Tensor unmatched = (a - shuffled).norm(2, 0).to(torch::kCPU);
    for (int64_t k = 0; k < matched.size(0); ++k) {
      match_distances.push_back(matched[k].item<float>());
      nonmatch_distances.push_back(unmatched[k].item<float>());
    }
  }
  net->train();
  if (match_distances.empty()) return absl::OkStatus();
  auto percentile = [](std::vector<float> v, double p) {
    std::sort(v.begin(), v.end());
    return v[std::min(v.size() - 1, static_cast<size_t>(p * v.size()))];
  };
  return WriteText(
      path, absl::StrFormat(
                "# Descriptor distances of true matches and of random pixel pairs on training-scene "
                "pairs.\n# match_threshold: the distance below which a best match is accepted "
                "(95th percentile of true-match distances).\nmatch_distance_p50: %.6f\n"
                "match_distance_p95: %.6f\nnonmatch_distance_p05: %.6f\n"
                "nonmatch_distance_p50: %.6f\nmatch_threshold: %.6f\nsamples: %d\n",
                percentile(match_distances, 0.5), percentile(match_distances, 0.95),
                percentile(nonmatch_distances, 0.05), percentile(nonmatch_distances, 0.5),
                percentile(match_distances, 0.95), static_cast<int>(match_distances.size())));
}

// The network to train: the checkpoint's in resume_dir (with its step and log), else
// o.initial_weights, else a fresh one of o.model.
absl::StatusOr<model::DescriptorNet> OpenNetwork(const TrainerOptions& o,
                                                 const fs::path& resume_dir,
                                                 Checkpoint* checkpoint) {
  if (resume_dir.empty()) {
    if (o.initial_weights.empty()) return model::DescriptorNet(o.model);
    absl::StatusOr<model::DescriptorNet> initial = model::LoadDescriptorNet(o.initial_weights);
    if (!initial.ok()) {
      return absl::Status(initial.status().code(),
                          absl::StrCat("initial weights ", o.initial_weights, ": ",
                                       initial.status().message()));
    }
    const model::ModelConfig& have = (*initial)->config();
    if (have.backbone != o.model.backbone || have.decoder != o.model.decoder ||
        have.descriptor_dim != o.model.descriptor_dim) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "initial weights %s are a %s + %s network with D=%d; the training options ask for %s + "
          "%s with D=%d (train with the preset the weights were trained with)",
          o.initial_weights, model::BackboneName(have.backbone), model::DecoderName(have.decoder),
          have.descriptor_dim, model::BackboneName(o.model.backbone),
          model::DecoderName(o.model.decoder), o.model.descriptor_dim));
    }
    return initial;
  }
  DON_ASSIGN_OR_RETURN(model::DescriptorNet net,
                       model::LoadDescriptorNet((resume_dir / "model.pt").string()));
  checkpoint->step = std::stoi(ReadText(resume_dir / "step"));
  checkpoint->log = ReadText(resume_dir / "log.csv");
  if (net->config().backbone != o.model.backbone || net->config().decoder != o.model.decoder ||
      net->config().descriptor_dim != o.model.descriptor_dim) {
    return absl::FailedPreconditionError(
        absl::StrCat("checkpoint in ", resume_dir.string(),
                     " has another architecture than requested; use a new output folder"));
  }
  return net;
}

// The step's loss: the mean over its pairs of each pair's loss (descriptors: 2P x D x H x W,
// pair p's images at 2p and 2p + 1); the pairs' loss terms go into *report.
torch::Tensor StepLoss(const torch::Tensor& descriptors, const std::vector<PreparedPair>& pairs,
                       const TrainerOptions& o, const LossOptions& loss_options,
                       torch::Device device, TrainingProgress* report) {
  torch::Tensor total = torch::zeros({}, descriptors.options());
  for (size_t p = 0; p < pairs.size(); ++p) {
    if (pairs[p].cross_object) {
      const LossTerms terms = CrossObjectLoss(
          descriptors[2 * p], descriptors[2 * p + 1], ToIndexTensor(pairs[p].object_a, device),
          ToIndexTensor(pairs[p].object_b, device), o.cross_object_margin,
          o.loss.hard_negative_scaling);
      total = total + terms.total;
      report->cross_object_loss += terms.cross_object / pairs.size();
      report->hard_negative_rate += terms.hard_negative_rate / pairs.size();
      ++report->cross_object_pairs;
      continue;
    }
    report->synthetic_multi_object_pairs += pairs[p].synthetic_multi_object;
    report->cross_instance_pairs += pairs[p].cross_instance;
    PairSupervision supervision;
    supervision.matches_a = ToIndexTensor(pairs[p].matches_a, device);
    supervision.matches_b = ToIndexTensor(pairs[p].matches_b, device);
    supervision.masked_pool_b = ToIndexTensor(pairs[p].masked_pool, device);
    supervision.background_pool_b = ToIndexTensor(pairs[p].background_pool, device);
    const LossTerms terms =
        PairLoss(descriptors[2 * p], descriptors[2 * p + 1], supervision, loss_options);
    total = total + terms.total;
    report->match_loss += terms.match / pairs.size();
    report->masked_nonmatch_loss += terms.masked_nonmatch / pairs.size();
    report->background_nonmatch_loss += terms.background_nonmatch / pairs.size();
    report->hard_negative_rate += terms.hard_negative_rate / pairs.size();
    report->matches_per_pair += static_cast<double>(terms.matches) / pairs.size();
  }
  return total / static_cast<double>(pairs.size());
}

// Pair k of a step's global batch (rank r draws k = r * pairs_per_step + p) comes from its own
// generator, so that N ranks of P pairs sample what one process of N * P pairs does. (Pair 0's
// seed is the one every pair of a step shared before data-parallel training.)
std::mt19937 PairGenerator(uint64_t seed, int step, int global_pair) {
  return std::mt19937(static_cast<uint32_t>(seed * 1000003u + step) +
                      static_cast<uint32_t>(global_pair) * 0x9E3779B9u);
}

// Data-parallel start: every rank takes rank 0's step, weights, BatchNorm statistics and
// optimizer state (rank 0's checkpoint when it resumed), so all start identical.
absl::Status SynchronizeStart(DataParallelGroup& group, model::DescriptorNet& net,
                              torch::optim::Adam& optimizer, Checkpoint* checkpoint) {
  std::string step = absl::StrCat(checkpoint->step);
  DON_RETURN_IF_ERROR(group.BroadcastBytes(&step, "the step to start from"));
  checkpoint->step = std::stoi(step);
  DON_RETURN_IF_ERROR(group.Broadcast(net->parameters(), "network parameters"));
  DON_RETURN_IF_ERROR(group.Broadcast(net->buffers(), "network buffers"));
  std::string state;
  if (group.rank() == 0) {
    std::ostringstream out;
    torch::save(optimizer, out);
    state = out.str();
  }
  DON_RETURN_IF_ERROR(group.BroadcastBytes(&state, "the optimizer state"));
  if (group.rank() != 0) {
    std::istringstream in(state);
    torch::load(optimizer, in);
  }
  return absl::OkStatus();
}

double ParameterSum(model::DescriptorNet& net) {
  torch::NoGradGuard no_grad;
  double sum = 0;
  for (const auto& p : net->parameters()) sum += p.to(torch::kFloat64).sum().item<double>();
  return sum;
}

// Cross-object, cross-instance and synthetic multi-object pairs need two labelled objects.
absl::Status CheckCrossObjectScenes(const TrainingDataset& dataset, const TrainerOptions& o) {
  if ((o.cross_object_probability > 0 || o.synthetic_multi_object_probability > 0 ||
       o.cross_instance_probability > 0) &&
      !dataset.HasCrossObjectPairs()) {
    std::string labels;
    for (int i = 0; i < dataset.num_scenes(); ++i) {
      absl::StrAppend(&labels, i ? "; " : "", dataset.scene(i).scene_dir().filename().string(),
                      ": ", dataset.object_labels(i).empty()
                                ? "(no label)"
                                : absl::StrJoin(dataset.object_labels(i), "+"));
    }
    return absl::FailedPreconditionError(absl::StrCat(
        "cross-object, cross-instance and synthetic multi-object pairs need scenes of at least two different "
        "labelled objects (scene_info.yaml object_labels, or scene labels given with the "
        "scenes); the scenes have: ", labels));
  }
  return absl::OkStatus();
}

// The scenes' canonical object frames when the run draws cross-instance pairs (written to
// canonical_frames.yaml by the rank that writes outputs), else none.
absl::StatusOr<SceneCanonicalFrames> CrossInstanceFrames(const TrainingDataset& dataset,
                                                         const TrainerOptions& o,
                                                         bool writes_outputs) {
  SceneCanonicalFrames canonical;
  if (o.cross_instance_probability > 0) {
    DON_ASSIGN_OR_RETURN(canonical, ComputeSceneCanonicalFrames(dataset, 12, 1500,
                                                                static_cast<uint32_t>(o.seed)));
    if (writes_outputs) {
      DON_RETURN_IF_ERROR(WriteText(o.output_dir / "canonical_frames.yaml",
                                    CanonicalFramesYaml(dataset, canonical)));
    }
  }
  return canonical;
}

// OpenNetwork's network in the run's precision, in training mode, on `device`.
absl::StatusOr<model::DescriptorNet> OpenNetworkOn(const TrainerOptions& o,
                                                   torch::Device device,
                                                   const fs::path& resume_dir,
                                                   Checkpoint* checkpoint) {
  DON_ASSIGN_OR_RETURN(model::DescriptorNet net, OpenNetwork(o, resume_dir, checkpoint));
  // The run's precision (not stored in weight files): bf16 autocast + channels-last weights,
  // or fp32; float32 master weights and optimizer state either way. Before the optimiser, so
  // that it holds the converted parameters.
  net->SetPrecision(o.model.precision);
  net->train();
  net->to(device);  // before the optimiser, so that its state lives on the device too
  return net;
}

// The pairs of step `for_step` of this rank (depend only on the seed, the step and the rank).
absl::StatusOr<std::vector<PreparedPair>> PrepareStep(
    const TrainingDataset& dataset, const TrainerOptions& o,
    const std::vector<CanonicalFrame>& canonical_frames, int for_step) {
  std::vector<PreparedPair> pairs;
  for (int p = 0; p < o.pairs_per_step; ++p) {
    std::mt19937 rng = PairGenerator(o.seed, for_step, o.distributed.rank * o.pairs_per_step + p);
    DON_ASSIGN_OR_RETURN(PreparedPair pair, PreparePair(dataset, o, canonical_frames, &rng));
    pairs.push_back(std::move(pair));
  }
  return pairs;
}

// What every step of a run uses.
struct StepContext {
  const TrainerOptions& o;
  torch::Device device;
  const LossOptions& loss_options;
  DataParallelGroup* group;  ///< null unless data-parallel
  model::DescriptorNet& net;
  torch::optim::Adam& optimizer;
};

// Data-parallel: every rank's gradients, and its loss terms for the report, averaged over the
// ranks; the seconds the all-reduce took.
absl::StatusOr<double> AverageOverRanks(DataParallelGroup& group, model::DescriptorNet& net,
                                        int step, double* loss, TrainingProgress* report) {
  std::vector<double> statistics = {
      *loss, report->match_loss, report->masked_nonmatch_loss,
      report->background_nonmatch_loss, report->cross_object_loss, report->hard_negative_rate,
      report->matches_per_pair};
  const double before = group.allreduce_seconds();
  DON_RETURN_IF_ERROR(group.AverageGradients(net->parameters(), &statistics, step));
  const double allreduce_seconds = group.allreduce_seconds() - before;
  *loss = statistics[0];
  report->match_loss = statistics[1];
  report->masked_nonmatch_loss = statistics[2];
  report->background_nonmatch_loss = statistics[3];
  report->cross_object_loss = statistics[4];
  report->hard_negative_rate = statistics[5];
  report->matches_per_pair = statistics[6];
  return allreduce_seconds;
}

// One optimiser step on `pairs` (step `step`'s, whose wait began at data_start): batch,
// forward, loss, backward, the ranks' average, Adam. The step's loss terms (report.loss
// included) in the returned report; its time added to *result's data, network, all-reduce
// and loss seconds.
absl::StatusOr<TrainingProgress> OptimizerStep(
    const StepContext& run, const std::vector<PreparedPair>& pairs, int step,
    std::chrono::steady_clock::time_point data_start, TrainingResult* result) {
  const torch::Tensor batch = BatchImages(pairs).to(run.device);
  const auto network_start = std::chrono::steady_clock::now();
  const torch::Tensor images = run.net->NormalizeImages(batch);
  // (The 180-degree rotations were applied to the images and indices in PreparePair.)
  const torch::Tensor descriptors = run.net->forward(images);
  const auto loss_start = std::chrono::steady_clock::now();
  TrainingProgress report;
  const torch::Tensor total =
      StepLoss(descriptors, pairs, run.o, run.loss_options, run.device, &report);
  const auto backward_start = std::chrono::steady_clock::now();
  run.optimizer.zero_grad();
  total.backward();
  double loss = total.item<double>();
  double allreduce_seconds = 0;
  if (run.group) {
    DON_ASSIGN_OR_RETURN(allreduce_seconds,
                         AverageOverRanks(*run.group, run.net, step, &loss, &report));
  }
  run.optimizer.step();
  const auto step_end = std::chrono::steady_clock::now();
  using Seconds = std::chrono::duration<double>;
  result->data_seconds += Seconds(network_start - data_start).count();
  result->network_seconds += Seconds(loss_start - network_start).count() +
                             Seconds(step_end - backward_start).count() - allreduce_seconds;
  result->allreduce_seconds += allreduce_seconds;
  result->loss_seconds += Seconds(backward_start - loss_start).count();
  report.loss = loss;
  return report;
}

// The step's progress fields (`step` steps done, `seconds` since this run began) and its line
// of the training log.
void RecordStep(const TrainerOptions& o, int step, double lr, double seconds, int first_step,
                TrainingProgress* report, Checkpoint* checkpoint) {
  report->step = step;
  report->total_steps = o.steps;
  report->learning_rate = lr;
  report->steps_per_second = (step - first_step) / std::max(1e-9, seconds);
  report->eta_seconds = (o.steps - step) / std::max(1e-9, report->steps_per_second);
  absl::StrAppendFormat(&checkpoint->log, "%d,%.6f,%.6f,%.6f,%.6f,%.6f,%.4f,%.0f,%.3g,%.2f\n",
                        step, report->loss, report->match_loss, report->masked_nonmatch_loss,
                        report->background_nonmatch_loss, report->cross_object_loss,
                        report->hard_negative_rate,
                        report->matches_per_pair, lr, seconds);
  checkpoint->step = step;
}

// The finished run's outputs: model.pt (written aside, then renamed into place; its path in
// result->model_path), training_log.csv, config.yaml and descriptor_stats.yaml.
absl::Status WriteTrainedModel(model::DescriptorNet& net, const TrainingDataset& dataset,
                               const TrainerOptions& o, torch::Device device,
                               const Checkpoint& checkpoint, TrainingResult* result) {
  result->model_path = o.output_dir / "model.pt";
  DON_RETURN_IF_ERROR(model::SaveDescriptorNet(net, (o.output_dir / "model.pt.tmp").string()));
  std::error_code error;
  fs::rename(o.output_dir / "model.pt.tmp", result->model_path, error);
  if (error) return absl::InternalError(absl::StrCat("cannot write ", result->model_path.string()));
  DON_RETURN_IF_ERROR(WriteText(o.output_dir / "training_log.csv", checkpoint.log));
  DON_RETURN_IF_ERROR(WriteText(o.output_dir / "config.yaml", ConfigYaml(o, result->steps)));
  return WriteDescriptorStats(net, dataset, o, device, o.output_dir / "descriptor_stats.yaml");
}

}  // namespace

absl::StatusOr<TrainingResult> Train(const TrainerOptions& o, const ProgressCallback& progress) {
  DON_RETURN_IF_ERROR(ValidateTrainerOptions(o));
  DON_ASSIGN_OR_RETURN(const torch::Device device, model::ResolveDevice(o.model.device));
  // Only rank 0 of a data-parallel run writes (checkpoints, logs, the model).
  const bool writes_outputs = o.distributed.rank == 0;
  // Fresh memory is expensive on this VM (first touch ~11 us per page): keep freed memory.
  common::UseCachingMallocPolicy();
  torch::set_num_threads(std::max(1, o.num_threads));
  DON_ASSIGN_OR_RETURN(std::unique_ptr<TrainingDataset> dataset,
                       TrainingDataset::Open(o.scenes, o.dataset));
  DON_RETURN_IF_ERROR(CheckCrossObjectScenes(*dataset, o));
  if (writes_outputs) {
    std::error_code error;
    fs::create_directories(o.output_dir, error);
    if (error || !fs::is_directory(o.output_dir)) {
      return absl::PermissionDeniedError(
          absl::StrCat("cannot create output folder ", o.output_dir.string()));
    }
  }
  const LossOptions loss_options = ToLossOptions(o.loss);
  DON_ASSIGN_OR_RETURN(const SceneCanonicalFrames canonical,
                       CrossInstanceFrames(*dataset, o, writes_outputs));
  std::unique_ptr<DataParallelGroup> group;
  if (o.distributed.world_size > 1) {
    DON_ASSIGN_OR_RETURN(group, DataParallelGroup::Create(o.distributed));
  }

  try {
    torch::manual_seed(o.seed);
    Checkpoint checkpoint;
    const fs::path resume_dir = writes_outputs ? FindCheckpoint(o.output_dir) : fs::path();
    DON_ASSIGN_OR_RETURN(model::DescriptorNet net,
                         OpenNetworkOn(o, device, resume_dir, &checkpoint));
    torch::optim::Adam optimizer(
        net->parameters(),
        torch::optim::AdamOptions(o.learning_rate).weight_decay(o.weight_decay));
    if (!resume_dir.empty()) torch::load(optimizer, (resume_dir / "optimizer.pt").string());
    if (group) DON_RETURN_IF_ERROR(SynchronizeStart(*group, net, optimizer, &checkpoint));
    if (checkpoint.log.empty()) {
      checkpoint.log =
          "step,loss,match,masked_nonmatch,background_nonmatch,cross_object,hard_negative_rate,"
          "matches,lr,seconds\n";
    }
    TrainingResult result;
    result.resumed_from_step = checkpoint.step;
    const auto start = std::chrono::steady_clock::now();
    int step = checkpoint.step;
    double last_loss = 0;
    // A step's pairs depend only on (seed, step), so the next step's are prepared on a thread
    // while this step's network runs (the data is off the critical path; only one thread uses
    // the dataset at a time). A pending preparation finishes before Train returns (the
    // future's destructor waits), so the dataset outlives it.
    const auto prepare = [&](int for_step) {
      return PrepareStep(*dataset, o, canonical.frames, for_step);
    };
    std::future<absl::StatusOr<std::vector<PreparedPair>>> next_pairs;
    if (step < o.steps) next_pairs = std::async(std::launch::async, prepare, step);
    const StepContext run{o, device, loss_options, group.get(), net, optimizer};
    std::optional<ThreadGovernor> governor;
    if (o.adaptive_threads) governor.emplace(o.num_threads);
    while (step < o.steps) {
      const double lr = o.learning_rate * std::pow(o.lr_decay, step / o.lr_decay_every);
      for (auto& group : optimizer.param_groups())
        static_cast<torch::optim::AdamOptions&>(group.options()).lr(lr);

      const auto data_start = std::chrono::steady_clock::now();
      DON_ASSIGN_OR_RETURN(std::vector<PreparedPair> pairs, next_pairs.get());
      if (step + 1 < o.steps) next_pairs = std::async(std::launch::async, prepare, step + 1);
      DON_ASSIGN_OR_RETURN(TrainingProgress report,
                           OptimizerStep(run, pairs, step, data_start, &result));
      last_loss = report.loss;
      ++step;
      report.threads = governor ? governor->threads() : std::max(1, o.num_threads);
      if (governor && governor->Update() != report.threads) {
        torch::set_num_threads(governor->threads());
      }
      const double seconds =
          std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
      RecordStep(o, step, lr, seconds, result.resumed_from_step, &report, &checkpoint);
      const bool keep_going = !progress || progress(report);
      if (writes_outputs && (step % o.checkpoint_every == 0 || step == o.steps || !keep_going)) {
        DON_RETURN_IF_ERROR(SaveCheckpoint(o.output_dir, net, optimizer, checkpoint));
      }
      if (!keep_going) {
        return absl::CancelledError(absl::StrCat("training cancelled at step ", step,
                                                 "; checkpoint saved, it resumes from there"));
      }
    }
    result.steps = step;
    result.final_loss = last_loss;
    result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    result.parameter_sum = ParameterSum(net);
    if (group) result.allreduce_bytes = group->bucket_bytes();
    if (!writes_outputs) return result;
    DON_RETURN_IF_ERROR(WriteTrainedModel(net, *dataset, o, device, checkpoint, &result));
    return result;
  } catch (const c10::Error& e) {
    return absl::InternalError(absl::StrCat("torch: ", e.what_without_backtrace()));
  }
}

}  // namespace don::training
