#include "core/eval/keypoint_eval.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <random>
#include <set>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "core/common/status_macros.h"
#include "core/eval/json_text.h"
#include "core/scene/scene_log.h"
#include "core/sim/ground_truth.h"
#include "core/sim/keypoint_projection.h"
#include "core/sim/object_library.h"
#include "opencv2/imgproc.hpp"

namespace don::eval {
namespace fs = std::filesystem;
namespace {

constexpr double kPckThresholdsPx[] = {10, 20, 40};

double Seconds(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - since).count();
}

// One instance of the class in one scene.
struct Slot {
  size_t scene = 0;
  int instance_id = 0;
  std::string object;
};

struct OpenedScene {
  scene::SceneLog log;
  sim::SceneKeypoints keypoints;
  std::vector<int> frames;  // with images and ground truth
};

}  // namespace

void KeypointMethodResult::Add(const std::string& keypoint, double error_px,
                               bool on_target_instance) {
  keypoints.push_back(keypoint);
  errors_px.push_back(error_px);
  on_target.push_back(on_target_instance);
}

MethodResult KeypointMethodResult::Summary(const std::string& keypoint) const {
  MethodResult summary;
  summary.method = method;
  for (size_t i = 0; i < errors_px.size(); ++i) {
    if (keypoint.empty() || keypoints[i] == keypoint) summary.errors_px.push_back(errors_px[i]);
  }
  return summary;
}

double KeypointMethodResult::OffTargetFraction(const std::string& keypoint) const {
  int count = 0, off = 0;
  for (size_t i = 0; i < on_target.size(); ++i) {
    if (!keypoint.empty() && keypoints[i] != keypoint) continue;
    ++count;
    off += !on_target[i];
  }
  return count == 0 ? NAN : static_cast<double>(off) / count;
}

std::vector<KeypointQuery> CrossInstanceQueries(const std::vector<VisibleKeypoint>& visible_a,
                                                const std::vector<VisibleKeypoint>& visible_b) {
  std::vector<KeypointQuery> queries;
  for (const auto& a : visible_a) {
    for (const auto& b : visible_b) {
      if (a.name == b.name) {
        queries.push_back({a.name, a.uv, b.uv});
        break;
      }
    }
  }
  return queries;
}

void ScoreKeypointQuery(const KeypointQuery& query, const cv::Point2d& found_b,
                        const cv::Mat& instance_b, int target_instance,
                        KeypointMethodResult* result) {
  DON_CHECK(instance_b.type() == CV_16UC1 && result != nullptr);
  const int u = std::clamp(static_cast<int>(std::lround(found_b.x)), 0, instance_b.cols - 1);
  const int v = std::clamp(static_cast<int>(std::lround(found_b.y)), 0, instance_b.rows - 1);
  result->Add(query.keypoint, cv::norm(found_b - query.b_true),
              instance_b.at<uint16_t>(v, u) == target_instance);
}

std::string KeypointEvalReport::Table() const {
  std::string out = absl::StrFormat(
      "cross-instance keypoints, class '%s': %d pairs, %d queries; pixel errors at full "
      "resolution\n",
      category, pairs, queries);
  for (const auto& [objects, count] : pairs_by_objects) {
    absl::StrAppendFormat(&out, "  pairs %s: %d\n", objects, count);
  }
  absl::StrAppendFormat(&out, "%-24s %-14s %6s %7s %7s %7s %7s %7s %8s\n", "method", "keypoint",
                        "n", "median", "mean", "PCK@10", "PCK@20", "PCK@40", "offobj%");
  for (const auto& m : methods) {
    std::vector<std::string> rows = keypoint_names;
    rows.push_back("");  // all
    for (const std::string& keypoint : rows) {
      const MethodResult s = m.Summary(keypoint);
      if (s.errors_px.empty()) continue;
      absl::StrAppendFormat(&out, "%-24s %-14s %6d %7.1f %7.1f %7.3f %7.3f %7.3f %8.1f\n", m.method,
                            keypoint.empty() ? "ALL" : keypoint, s.errors_px.size(), s.Median(),
                            s.Mean(), s.Pck(10), s.Pck(20), s.Pck(40),
                            100.0 * m.OffTargetFraction(keypoint));
    }
  }
  return out;
}

std::string KeypointEvalReport::Json() const {
  std::string out = absl::StrFormat(
      "{\"evaluation\": \"cross_instance_keypoints\", \"category\": \"%s\", \"pairs\": %d, "
      "\"queries\": %d, \"pairs_by_objects\": {",
      JsonEscape(category), pairs, queries);
  bool first = true;
  for (const auto& [objects, count] : pairs_by_objects) {
    absl::StrAppendFormat(&out, "%s\"%s\": %d", first ? "" : ", ", JsonEscape(objects), count);
    first = false;
  }
  out += "}, \"keypoints\": [";
  for (size_t i = 0; i < keypoint_names.size(); ++i) {
    absl::StrAppend(&out, i ? ", " : "", "\"", JsonEscape(keypoint_names[i]), "\"");
  }
  out += "], \"methods\": [";
  auto summary_json = [&](const KeypointMethodResult& m, const std::string& keypoint) {
    const MethodResult s = m.Summary(keypoint);
    return absl::StrFormat(
        "{\"queries\": %d, \"median_px\": %s, \"mean_px\": %s, \"pck10\": %s, \"pck20\": %s, "
        "\"pck40\": %s, \"off_object_fraction\": %s}",
        s.errors_px.size(), JsonNumber(s.Median()), JsonNumber(s.Mean()), JsonNumber(s.Pck(10)),
        JsonNumber(s.Pck(20)), JsonNumber(s.Pck(40)), JsonNumber(m.OffTargetFraction(keypoint)));
  };
  for (size_t i = 0; i < methods.size(); ++i) {
    const auto& m = methods[i];
    absl::StrAppendFormat(&out, "%s{\"method\": \"%s\", \"seconds\": %s, \"overall\": %s, ",
                          i ? ", " : "", JsonEscape(m.method),
                          JsonNumber(i < method_seconds.size() ? method_seconds[i] : NAN, 3),
                          summary_json(m, ""));
    out += "\"per_keypoint\": {";
    for (size_t k = 0; k < keypoint_names.size(); ++k) {
      absl::StrAppend(&out, k ? ", " : "", "\"", JsonEscape(keypoint_names[k]),
                      "\": ", summary_json(m, keypoint_names[k]));
    }
    out += "}, \"queries\": [";
    for (size_t q = 0; q < m.errors_px.size(); ++q) {
      absl::StrAppendFormat(&out, "%s{\"keypoint\": \"%s\", \"error_px\": %s, \"on_object\": %s}",
                            q ? ", " : "", JsonEscape(m.keypoints[q]),
                            JsonNumber(m.errors_px[q], 2), m.on_target[q] ? "true" : "false");
    }
    out += "]}";
  }
  return out + "]}\n";
}

std::string KeypointEvalReport::ResultLine() const {
  std::string out =
      absl::StrFormat("RESULT category=%s pairs=%d queries=%d", category, pairs, queries);
  for (const auto& m : methods) {
    std::string key = m.method;
    std::replace(key.begin(), key.end(), ' ', '_');
    const MethodResult s = m.Summary();
    absl::StrAppendFormat(&out,
                          " %s_median_px=%.2f %s_mean_px=%.2f %s_pck10=%.3f %s_pck20=%.3f "
                          "%s_pck40=%.3f %s_offobj=%.3f",
                          key, s.Median(), key, s.Mean(), key, s.Pck(10), key, s.Pck(20), key,
                          s.Pck(40), key, m.OffTargetFraction());
  }
  return out;
}

namespace {

// Each scene with its keypoints and the frames that have ground truth (FAILED_PRECONDITION for
// a scene without any).
absl::StatusOr<std::vector<OpenedScene>> OpenKeypointScenes(const std::vector<fs::path>& scene_dirs,
                                                            const sim::ObjectLibrary& library) {
  std::vector<OpenedScene> scenes;
  for (const fs::path& dir : scene_dirs) {
    DON_ASSIGN_OR_RETURN(scene::SceneLog log, scene::SceneLog::Open(dir));
    DON_ASSIGN_OR_RETURN(sim::SceneKeypoints keypoints, sim::SceneKeypoints::Open(dir, library));
    std::vector<int> frames;
    for (int index : log.FrameIndices()) {
      if (log.HasImages(index) &&
          fs::exists(log.ground_truth_dir() / (scene::FrameStem(index) + "_depth_100um.png"))) {
        frames.push_back(index);
      }
    }
    if (frames.empty()) {
      return absl::FailedPreconditionError(
          absl::StrCat("scene ", dir.string(), " has no frames with ground truth"));
    }
    scenes.push_back({std::move(log), std::move(keypoints), std::move(frames)});
  }
  return scenes;
}

}  // namespace

absl::StatusOr<KeypointEvalReport> EvaluateKeypoints(const std::vector<ModelUnderTest>& models,
                                                     const std::vector<fs::path>& scene_dirs,
                                                     const KeypointEvalOptions& options) {
  if (scene_dirs.empty()) return absl::InvalidArgumentError("no evaluation scenes given");
  DON_ASSIGN_OR_RETURN(sim::ObjectLibrary library, sim::ObjectLibrary::Create());
  DON_ASSIGN_OR_RETURN(const std::vector<OpenedScene> scenes,
                       OpenKeypointScenes(scene_dirs, library));
  KeypointEvalReport report;
  report.category = options.category;
  if (report.category.empty()) {
    for (const auto& k : scenes.front().keypoints.keypoints()) {
      report.category = k.category;
      break;
    }
  }
  if (report.category.empty()) {
    return absl::InvalidArgumentError(absl::StrCat("scene ", scene_dirs.front().string(),
                                                   " shows no object with keypoints (objects with "
                                                   "keypoints: ",
                                                   absl::StrJoin(sim::ObjectsWithKeypoints(), ", "),
                                                   ")"));
  }
  // The class's instances in every scene.
  std::vector<Slot> slots;
  std::set<std::string> instances;
  for (size_t s = 0; s < scenes.size(); ++s) {
    std::set<int> seen;
    for (const auto& k : scenes[s].keypoints.keypoints()) {
      if (k.category != report.category || !seen.insert(k.instance_id).second) continue;
      slots.push_back({s, k.instance_id, k.object});
      instances.insert(k.object);
    }
  }
  const std::set<std::string> targets(options.target_objects.begin(), options.target_objects.end());
  for (const std::string& target : targets) {
    if (!instances.count(target)) {
      return absl::InvalidArgumentError(absl::StrCat(
          "target object '", target, "' is in none of the scenes (instances of class '",
          report.category, "' there: ", absl::StrJoin(instances, ", "), ")"));
    }
  }
  std::vector<std::pair<size_t, size_t>> slot_pairs;  // (A, B)
  for (size_t a = 0; a < slots.size(); ++a) {
    for (size_t b = 0; b < slots.size(); ++b) {
      if (slots[a].object == slots[b].object) continue;
      if (!targets.empty() && (targets.count(slots[a].object) || !targets.count(slots[b].object)))
        continue;
      slot_pairs.emplace_back(a, b);
    }
  }
  if (slot_pairs.empty()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "cross-instance pairs need two different instances of class '", report.category,
        "' (with --target-objects: one of them outside the targets); the scenes show: ",
        instances.empty() ? "none" : absl::StrJoin(instances, ", ")));
  }

  for (const auto& m : models) report.methods.push_back({m.name, {}, {}, {}});
  const size_t mask_centre = report.methods.size(), same_pixel = mask_centre + 1;
  report.methods.push_back({"baseline mask centre", {}, {}, {}});
  report.methods.push_back({"baseline same pixel", {}, {}, {}});
  report.method_seconds.assign(report.methods.size(), 0.0);
  std::set<std::string> names_used;
  std::mt19937 rng(options.seed);
  sim::KeypointVisibilityOptions visibility;
  visibility.depth_tolerance_m = options.depth_tolerance_m;
  int attempts = 0;
  while (report.pairs < options.pairs && attempts++ < options.pairs * 40) {
    std::uniform_int_distribution<size_t> pick_pair(0, slot_pairs.size() - 1);
    const auto [slot_a, slot_b] = slot_pairs[pick_pair(rng)];
    const Slot& X = slots[slot_a];
    const Slot& Y = slots[slot_b];
    const OpenedScene& A = scenes[X.scene];
    const OpenedScene& B = scenes[Y.scene];
    std::uniform_int_distribution<size_t> pick_a(0, A.frames.size() - 1),
        pick_b(0, B.frames.size() - 1);
    const int fa = A.frames[pick_a(rng)], fb = B.frames[pick_b(rng)];
    DON_ASSIGN_OR_RETURN(sim::GroundTruthFrame ta,
                         sim::ReadGroundTruthFrame(A.log.ground_truth_dir(), fa));
    DON_ASSIGN_OR_RETURN(sim::GroundTruthFrame tb,
                         sim::ReadGroundTruthFrame(B.log.ground_truth_dir(), fb));
    DON_ASSIGN_OR_RETURN(auto seen_a, A.keypoints.Observe(fa, ta, visibility));
    DON_ASSIGN_OR_RETURN(auto seen_b, B.keypoints.Observe(fb, tb, visibility));
    auto visible_of = [](const std::vector<sim::KeypointObservation>& seen, int instance_id) {
      std::vector<VisibleKeypoint> visible;
      for (const auto& o : seen) {
        if (o.keypoint.instance_id == instance_id && o.visible) {
          visible.push_back({o.keypoint.name, cv::Point2d(o.pixel.x, o.pixel.y)});
        }
      }
      return visible;
    };
    const std::vector<KeypointQuery> queries =
        CrossInstanceQueries(visible_of(seen_a, X.instance_id), visible_of(seen_b, Y.instance_id));
    const cv::Mat mask_full = tb.instance == Y.instance_id;
    if (queries.empty() || cv::countNonZero(mask_full) < 50) continue;
    ++report.pairs;
    report.queries += static_cast<int>(queries.size());
    ++report.pairs_by_objects[absl::StrCat(X.object, "->", Y.object)];
    for (const auto& q : queries) names_used.insert(q.keypoint);

    const cv::Moments moments = cv::moments(mask_full, true);
    const cv::Point2d centre(moments.m10 / moments.m00, moments.m01 / moments.m00);
    for (const auto& q : queries) {
      ScoreKeypointQuery(q, centre, tb.instance, Y.instance_id, &report.methods[mask_centre]);
      ScoreKeypointQuery(q, q.a, tb.instance, Y.instance_id, &report.methods[same_pixel]);
    }
    if (models.empty()) continue;
    DON_ASSIGN_OR_RETURN(cv::Mat rgb_a, A.log.ReadRgb(fa));
    DON_ASSIGN_OR_RETURN(cv::Mat rgb_b, B.log.ReadRgb(fb));
    const int full_width = rgb_b.cols, full_height = rgb_b.rows;
    for (size_t m = 0; m < models.size(); ++m) {
      const auto start = std::chrono::steady_clock::now();
      const double scale = static_cast<double>(models[m].image_width) / full_width;
      const cv::Size size(models[m].image_width,
                          static_cast<int>(std::lround(full_height * scale)));
      cv::Mat small_a, small_b, mask_b;
      cv::resize(rgb_a, small_a, size, 0, 0, cv::INTER_AREA);
      cv::resize(rgb_b, small_b, size, 0, 0, cv::INTER_AREA);
      cv::resize(mask_full, mask_b, size, 0, 0, cv::INTER_NEAREST);
      DON_ASSIGN_OR_RETURN(cv::Mat da, models[m].model->Compute(small_a));
      DON_ASSIGN_OR_RETURN(cv::Mat db, models[m].model->Compute(small_b));
      for (const auto& q : queries) {
        const cv::Point query_a(static_cast<int>(std::lround(q.a.x)),
                                static_cast<int>(std::lround(q.a.y)));
        const cv::Point true_b(static_cast<int>(std::lround(q.b_true.x)),
                               static_cast<int>(std::lround(q.b_true.y)));
        DON_ASSIGN_OR_RETURN(DescriptorQueryResult match,
                             MatchDescriptorImages(da, db, mask_b, scale, query_a, true_b));
        ScoreKeypointQuery(q, match.found_b, tb.instance, Y.instance_id, &report.methods[m]);
      }
      report.method_seconds[m] += Seconds(start);
    }
  }
  if (report.pairs == 0) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "found no frame pair of two different '%s' instances with a keypoint visible in both "
        "(%d attempts)",
        report.category, attempts - 1));
  }
  report.keypoint_names.assign(names_used.begin(), names_used.end());
  return report;
}

}  // namespace don::eval
