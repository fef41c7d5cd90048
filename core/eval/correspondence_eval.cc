#include "core/eval/correspondence_eval.h"

#include <algorithm>
#include <cmath>
#include <numeric>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/common/status_macros.h"
#include "core/model/best_match.h"
#include "core/scene/scene_log.h"
#include "core/sim/ground_truth.h"
#include "opencv2/imgproc.hpp"
#include "yaml-cpp/yaml.h"

namespace don::eval {
namespace fs = std::filesystem;

double MethodResult::Median() const {
  if (errors_px.empty()) return NAN;
  std::vector<double> v = errors_px;
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

double MethodResult::Mean() const {
  if (errors_px.empty()) return NAN;
  return std::accumulate(errors_px.begin(), errors_px.end(), 0.0) / errors_px.size();
}

double MethodResult::Pck(double k_px) const {
  if (errors_px.empty()) return NAN;
  return static_cast<double>(std::count_if(errors_px.begin(), errors_px.end(),
                                           [&](double e) { return e <= k_px; })) /
         errors_px.size();
}

double MethodResult::AucPck(double max_px) const {
  double sum = 0;
  const int steps = static_cast<int>(max_px);
  for (int k = 1; k <= steps; ++k) sum += Pck(k);
  return sum / steps;
}

double MethodResult::FractionBelowNormalized(double fraction, double diagonal_px) const {
  return Pck(fraction * diagonal_px);
}

std::string EvalReport::Table() const {
  std::string out = absl::StrFormat(
      "%d pairs, %d queries; pixel errors at full resolution (diagonal %.0f px)\n", pairs,
      queries, image_diagonal_px);
  absl::StrAppendFormat(&out, "%-22s %8s %8s %7s %7s %7s %7s %7s %8s %9s\n", "method",
                        "median", "mean", "PCK@3", "PCK@5", "PCK@10", "PCK@20", "AUC100",
                        "<13%diag", "closer%");
  for (const auto& m : methods) {
    double closer = NAN;
    if (!m.fraction_closer.empty()) {
      closer = 100.0 * std::accumulate(m.fraction_closer.begin(), m.fraction_closer.end(), 0.0) /
               m.fraction_closer.size();
    }
    absl::StrAppendFormat(&out, "%-22s %8.1f %8.1f %7.3f %7.3f %7.3f %7.3f %7.3f %8.3f %9.2f\n",
                          m.method, m.Median(), m.Mean(), m.Pck(3), m.Pck(5), m.Pck(10),
                          m.Pck(20), m.AucPck(), m.FractionBelowNormalized(0.13, image_diagonal_px),
                          closer);
  }
  return out;
}

std::string EvalReport::Json() const {
  std::string out = absl::StrFormat("{\"pairs\": %d, \"queries\": %d, \"image_diagonal_px\": %.1f, \"methods\": [", pairs, queries, image_diagonal_px);
  for (size_t i = 0; i < methods.size(); ++i) {
    const auto& m = methods[i];
    absl::StrAppendFormat(
        &out,
        "%s{\"method\": \"%s\", \"median_px\": %.3f, \"mean_px\": %.3f, \"pck3\": %.4f, "
        "\"pck5\": %.4f, \"pck10\": %.4f, \"pck20\": %.4f, \"auc_pck_100\": %.4f, "
        "\"fraction_below_13pct_diagonal\": %.4f, \"errors_px\": [",
        i ? ", " : "", m.method, m.Median(), m.Mean(), m.Pck(3), m.Pck(5), m.Pck(10), m.Pck(20),
        m.AucPck(), m.FractionBelowNormalized(0.13, image_diagonal_px));
    for (size_t k = 0; k < m.errors_px.size(); ++k) {
      absl::StrAppendFormat(&out, "%s%.2f", k ? ", " : "", m.errors_px[k]);
    }
    out += "]}";
  }
  return out + "]}\n";
}

std::string EvalReport::ResultLine() const {
  std::string out = absl::StrFormat("RESULT pairs=%d queries=%d", pairs, queries);
  for (const auto& m : methods) {
    std::string key = m.method;
    std::replace(key.begin(), key.end(), ' ', '_');
    absl::StrAppendFormat(&out, " %s_median_px=%.2f %s_pck10=%.3f %s_auc=%.3f", key, m.Median(),
                          key, m.Pck(10), key, m.AucPck());
  }
  return out;
}

namespace {

struct EvalScene {
  scene::SceneLog log;
  std::map<int, std::string> names;  // instance id -> object name
  std::vector<int> frames;           // frames with images and ground truth
};

absl::StatusOr<EvalScene> OpenScene(const fs::path& dir) {
  DON_ASSIGN_OR_RETURN(scene::SceneLog log, scene::SceneLog::Open(dir));
  EvalScene scene{std::move(log), {}, {}};
  const fs::path world = scene.log.ground_truth_dir() / "world.yaml";
  if (!fs::exists(world)) {
    return absl::FailedPreconditionError(absl::StrCat(
        "scene ", dir.string(), " has no ground_truth/world.yaml: evaluation needs a scene "
        "collected by the simulator"));
  }
  try {
    const YAML::Node root = YAML::LoadFile(world.string());
    for (const auto& object : root["objects"]) {
      scene.names[object["instance_id"].as<int>()] = object["name"].as<std::string>();
    }
  } catch (const YAML::Exception& e) {
    return absl::InvalidArgumentError(absl::StrCat(world.string(), ": ", e.what()));
  }
  for (int index : scene.log.FrameIndices()) {
    if (scene.log.HasImages(index) &&
        fs::exists(scene.log.ground_truth_dir() / (scene::FrameStem(index) + "_surface_O.png"))) {
      scene.frames.push_back(index);
    }
  }
  if (scene.frames.empty()) {
    return absl::FailedPreconditionError(
        absl::StrCat("scene ", dir.string(), " has no frames with ground truth"));
  }
  return scene;
}

int InstanceOf(const EvalScene& scene, const std::string& name) {
  for (const auto& [id, object] : scene.names) {
    if (object == name) return id;
  }
  return 0;
}

struct Query {
  cv::Point a, b_true;
};

}  // namespace

absl::StatusOr<EvalReport> EvaluateCorrespondences(const std::vector<ModelUnderTest>& models,
                                                   const std::vector<fs::path>& scene_dirs,
                                                   const EvalOptions& options) {
  if (scene_dirs.empty()) return absl::InvalidArgumentError("no evaluation scenes given");
  std::vector<EvalScene> scenes;
  for (const auto& dir : scene_dirs) {
    DON_ASSIGN_OR_RETURN(EvalScene scene, OpenScene(dir));
    scenes.push_back(std::move(scene));
  }
  const std::string object =
      !options.object.empty() ? options.object
                              : (scenes.front().names.empty() ? "" : scenes.front().names.begin()->second);
  if (object.empty() || InstanceOf(scenes.front(), object) == 0) {
    return absl::InvalidArgumentError(absl::StrCat("object '", object, "' is not in scene ",
                                                   scene_dirs.front().string()));
  }
  const bool cross = options.cross_scene && scenes.size() > 1;
  std::mt19937 rng(options.seed);
  EvalReport report;
  const int full_width = scenes.front().log.camera().width();
  const int full_height = scenes.front().log.camera().height();
  report.image_diagonal_px = std::hypot(full_width, full_height);
  for (const auto& m : models) report.methods.push_back({m.name, {}, {}});
  report.methods.push_back({"baseline mask centre", {}, {}});
  report.methods.push_back({"baseline same pixel", {}, {}});
  const size_t mask_centre = models.size(), same_pixel = models.size() + 1;

  int attempts = 0;
  while (report.pairs < options.pairs && attempts++ < options.pairs * 20) {
    std::uniform_int_distribution<size_t> pick_scene(0, scenes.size() - 1);
    const size_t sa = pick_scene(rng);
    size_t sb = sa;
    while (cross && sb == sa) sb = pick_scene(rng);
    const EvalScene& A = scenes[sa];
    const EvalScene& B = scenes[sb];
    const int ia = InstanceOf(A, object), ib = InstanceOf(B, object);
    if (ia == 0 || ib == 0) continue;
    std::uniform_int_distribution<size_t> pick_a(0, A.frames.size() - 1),
        pick_b(0, B.frames.size() - 1);
    const int fa = A.frames[pick_a(rng)], fb = B.frames[pick_b(rng)];
    if (sa == sb && fa == fb) continue;
    DON_ASSIGN_OR_RETURN(sim::GroundTruthFrame ta, sim::ReadGroundTruthFrame(A.log.ground_truth_dir(), fa));
    DON_ASSIGN_OR_RETURN(sim::GroundTruthFrame tb, sim::ReadGroundTruthFrame(B.log.ground_truth_dir(), fb));
    // Object pixels and their surface points in B.
    std::vector<cv::Point> pixels_b;
    std::vector<cv::Vec3f> surface_b;
    for (int r = 0; r < tb.instance.rows; ++r) {
      for (int c = 0; c < tb.instance.cols; ++c) {
        if (tb.instance.at<uint16_t>(r, c) == ib) {
          pixels_b.emplace_back(c, r);
          surface_b.push_back(tb.surface_O.at<cv::Vec3f>(r, c));
        }
      }
    }
    std::vector<cv::Point> pixels_a;
    for (int r = 0; r < ta.instance.rows; ++r)
      for (int c = 0; c < ta.instance.cols; ++c)
        if (ta.instance.at<uint16_t>(r, c) == ia) pixels_a.emplace_back(c, r);
    if (pixels_b.size() < 50 || pixels_a.size() < 50) continue;
    std::shuffle(pixels_a.begin(), pixels_a.end(), rng);
    std::vector<Query> queries;
    const double tolerance2 = options.visibility_tolerance_m * options.visibility_tolerance_m;
    for (size_t k = 0; k < pixels_a.size() && k < 400 &&
                       static_cast<int>(queries.size()) < options.queries_per_pair;
         ++k) {
      const cv::Vec3f s = ta.surface_O.at<cv::Vec3f>(pixels_a[k]);
      double best = 1e18;
      size_t best_index = 0;
      for (size_t j = 0; j < surface_b.size(); ++j) {
        const cv::Vec3f d = surface_b[j] - s;
        const double d2 = d.dot(d);
        if (d2 < best) {
          best = d2;
          best_index = j;
        }
      }
      if (best <= tolerance2) queries.push_back({pixels_a[k], pixels_b[best_index]});
    }
    if (queries.size() < 3) continue;
    ++report.pairs;
    report.queries += static_cast<int>(queries.size());

    // Baselines.
    cv::Point2d centre(0, 0);
    for (const auto& p : pixels_b) centre += cv::Point2d(p.x, p.y);
    centre *= 1.0 / pixels_b.size();
    for (const Query& q : queries) {
      report.methods[mask_centre].errors_px.push_back(cv::norm(centre - cv::Point2d(q.b_true)));
      report.methods[same_pixel].errors_px.push_back(cv::norm(cv::Point2d(q.a - q.b_true)));
    }
    // Models.
    DON_ASSIGN_OR_RETURN(cv::Mat rgb_a, A.log.ReadRgb(fa));
    DON_ASSIGN_OR_RETURN(cv::Mat rgb_b, B.log.ReadRgb(fb));
    for (size_t m = 0; m < models.size(); ++m) {
      const double scale = static_cast<double>(models[m].image_width) / full_width;
      const cv::Size size(models[m].image_width,
                          static_cast<int>(std::lround(full_height * scale)));
      cv::Mat small_a, small_b, mask_b;
      cv::resize(rgb_a, small_a, size, 0, 0, cv::INTER_AREA);
      cv::resize(rgb_b, small_b, size, 0, 0, cv::INTER_AREA);
      cv::resize(tb.instance == ib, mask_b, size, 0, 0, cv::INTER_NEAREST);
      DON_ASSIGN_OR_RETURN(cv::Mat da, models[m].model->Compute(small_a));
      DON_ASSIGN_OR_RETURN(cv::Mat db, models[m].model->Compute(small_b));
      auto to_small = [&](cv::Point p) {
        return cv::Point(std::clamp(static_cast<int>(std::lround((p.x + 0.5) * scale - 0.5)), 0, size.width - 1),
                         std::clamp(static_cast<int>(std::lround((p.y + 0.5) * scale - 0.5)), 0, size.height - 1));
      };
      const int object_pixels = std::max(1, cv::countNonZero(mask_b));
      for (const Query& q : queries) {
        const cv::Point qa = to_small(q.a), qb = to_small(q.b_true);
        DON_ASSIGN_OR_RETURN(std::vector<float> reference, model::DescriptorAt(da, qa.x, qa.y));
        DON_ASSIGN_OR_RETURN(model::BestMatch best, model::FindBestMatch(db, reference));
        const cv::Point2d found((best.u + 0.5) / scale - 0.5, (best.v + 0.5) / scale - 0.5);
        report.methods[m].errors_px.push_back(cv::norm(found - cv::Point2d(q.b_true)));
        const float true_distance = best.distance_map.at<float>(qb);
        cv::Mat closer = (best.distance_map < true_distance) & mask_b;
        report.methods[m].fraction_closer.push_back(
            static_cast<double>(cv::countNonZero(closer)) / object_pixels);
      }
    }
  }
  if (report.pairs == 0) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "found no frame pair where '%s' is visible in both frames with matching surface points",
        object));
  }
  return report;
}

}  // namespace don::eval
