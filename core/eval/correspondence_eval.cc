#include "core/eval/correspondence_eval.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <numeric>
#include <optional>
#include <random>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/common/status_macros.h"
#include "core/eval/json_text.h"
#include "core/eval/plots.h"
#include "core/model/best_match.h"
#include "core/model/model_resolution.h"
#include "core/model/reference_views.h"
#include "core/scene/scene_log.h"
#include "core/sim/ground_truth.h"
#include "opencv2/imgcodecs.hpp"
#include "opencv2/imgproc.hpp"
#include "yaml-cpp/yaml.h"

namespace don::eval {
namespace fs = std::filesystem;

std::string EvalReport::Table() const {
  std::string out = absl::StrFormat(
      "%s: %d pairs, %d queries; pixel errors at full resolution (diagonal %.0f px); 3D error in "
      "the object frame over on-object matches\n",
      object.empty() ? "object" : object, pairs, queries, image_diagonal_px);
  absl::StrAppendFormat(&out, "%-24s %7s %7s %6s %6s %6s %6s %6s %8s %8s %8s %8s %8s %7s\n",
                        "method", "median", "mean", "PCK@3", "PCK@5", "PCK@10", "PCK@20", "AUC100",
                        "<13%diag", "closer%", "3Dmed_mm", "offobj%", "wrongobj%", "time_s");
  for (size_t i = 0; i < methods.size(); ++i) {
    const auto& m = methods[i];
    absl::StrAppendFormat(
        &out,
        "%-24s %7.1f %7.1f %6.3f %6.3f %6.3f %6.3f %6.3f %8.3f %8.2f %8.1f %8.1f %8.1f %7.1f\n",
        m.method, m.Median(), m.Mean(), m.Pck(3), m.Pck(5), m.Pck(10), m.Pck(20), m.AucPck(),
        m.FractionBelowNormalized(0.13, image_diagonal_px), 100.0 * m.MeanFractionCloser(),
        1000.0 * m.Median3dM(), 100.0 * m.OffObjectFraction(), 100.0 * m.WrongObjectFraction(),
        i < method_seconds.size() ? method_seconds[i] : NAN);
  }
  for (const auto& note : notes) absl::StrAppend(&out, "note: ", note, "\n");
  return out;
}

std::string EvalReport::Json() const {
  std::string out = absl::StrFormat(
      "{\"object\": \"%s\", \"pairs\": %d, \"queries\": %d, \"image_diagonal_px\": %.1f, "
      "\"notes\": [",
      JsonEscape(object), pairs, queries, image_diagonal_px);
  for (size_t i = 0; i < notes.size(); ++i) {
    absl::StrAppend(&out, i ? ", " : "", "\"", JsonEscape(notes[i]), "\"");
  }
  out += "], \"methods\": [";
  for (size_t i = 0; i < methods.size(); ++i) {
    const auto& m = methods[i];
    absl::StrAppendFormat(
        &out,
        "%s{\"method\": \"%s\", \"median_px\": %s, \"mean_px\": %s, \"pck3\": %s, "
        "\"pck5\": %s, \"pck10\": %s, \"pck20\": %s, \"auc_pck_100\": %s, "
        "\"fraction_below_13pct_diagonal\": %s, \"mean_fraction_closer\": %s, "
        "\"median_3d_error_mm\": %s, \"mean_3d_error_mm\": %s, \"off_object_fraction\": %s, "
        "\"wrong_object_fraction\": %s, \"seconds\": %s, \"errors_px\": [",
        i ? ", " : "", JsonEscape(m.method), JsonNumber(m.Median()), JsonNumber(m.Mean()),
        JsonNumber(m.Pck(3)), JsonNumber(m.Pck(5)), JsonNumber(m.Pck(10)), JsonNumber(m.Pck(20)),
        JsonNumber(m.AucPck()), JsonNumber(m.FractionBelowNormalized(0.13, image_diagonal_px)),
        JsonNumber(m.MeanFractionCloser()), JsonNumber(1000.0 * m.Median3dM(), 3),
        JsonNumber(1000.0 * m.Mean3dM(), 3), JsonNumber(m.OffObjectFraction()),
        JsonNumber(m.WrongObjectFraction()),
        JsonNumber(i < method_seconds.size() ? method_seconds[i] : NAN, 3));
    for (size_t k = 0; k < m.errors_px.size(); ++k) {
      absl::StrAppend(&out, k ? ", " : "", JsonNumber(m.errors_px[k], 2));
    }
    out += "], \"errors_3d_mm\": [";
    for (size_t k = 0; k < m.errors_3d_m.size(); ++k) {
      absl::StrAppend(&out, k ? ", " : "", JsonNumber(1000.0 * m.errors_3d_m[k], 2));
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
    absl::StrAppendFormat(&out,
                          " %s_median_px=%.2f %s_pck3=%.3f %s_pck5=%.3f %s_pck10=%.3f %s_auc=%.3f"
                          " %s_below13=%.3f %s_median3d_mm=%.1f %s_offobj=%.3f %s_wrongobj=%.3f",
                          key, m.Median(), key, m.Pck(3), key, m.Pck(5), key, m.Pck(10), key,
                          m.AucPck(), key,
                          m.FractionBelowNormalized(0.13, image_diagonal_px), key,
                          1000.0 * m.Median3dM(), key, m.OffObjectFraction(), key,
                          m.WrongObjectFraction());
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
    return absl::FailedPreconditionError(
        absl::StrCat("scene ", dir.string(),
                     " has no ground_truth/world.yaml: evaluation needs a scene "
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
  cv::Vec3f surface_O;  // the point of the object seen at a
};

double Seconds(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - since).count();
}

cv::Point2d FullToSmallScale(cv::Point p, double scale) {
  return {(p.x + 0.5) * scale - 0.5, (p.y + 0.5) * scale - 0.5};
}

// A stride-s grid map (grid point j at s/2 + j*s) as a full-resolution map: every pixel takes its
// nearest grid point, which is exactly a nearest-neighbour upscale by s, cropped.
cv::Mat GridMapToFull(const cv::Mat& grid_map, int stride, cv::Size full) {
  cv::Mat up;
  cv::resize(grid_map, up, cv::Size(grid_map.cols * stride, grid_map.rows * stride), 0, 0,
             cv::INTER_NEAREST);
  cv::Mat out(full, CV_32F, cv::Scalar(std::numeric_limits<float>::infinity()));
  const cv::Rect roi(0, 0, std::min(full.width, up.cols), std::min(full.height, up.rows));
  up(roi).copyTo(out(roi));
  return out;
}

// Per-model descriptor images kept for the descriptor figure.
struct DescriptorSample {
  cv::Mat rgb;                       // at the first model's resolution
  std::vector<cv::Mat> descriptors;  // one per model
};

}  // namespace

absl::StatusOr<DescriptorQueryResult> MatchDescriptorImages(const cv::Mat& descriptors_a,
                                                            const cv::Mat& descriptors_b,
                                                            const cv::Mat& mask_b, double scale,
                                                            cv::Point query_a, cv::Point true_b,
                                                            bool subpixel,
                                                            const std::vector<float>* given) {
  if (descriptors_a.empty() || descriptors_b.empty() || !(scale > 0) ||
      mask_b.size() != descriptors_b.size() || mask_b.type() != CV_8UC1) {
    return absl::InvalidArgumentError(
        absl::StrFormat("descriptor images %dx%d / %dx%d, mask %dx%d type %d, scale %g",
                        descriptors_a.cols, descriptors_a.rows, descriptors_b.cols,
                        descriptors_b.rows, mask_b.cols, mask_b.rows, mask_b.type(), scale));
  }
  auto to_small = [&](cv::Point p, cv::Size size) {
    const cv::Point2d s = FullToSmallScale(p, scale);
    return cv::Point(std::clamp(static_cast<int>(std::lround(s.x)), 0, size.width - 1),
                     std::clamp(static_cast<int>(std::lround(s.y)), 0, size.height - 1));
  };
  const cv::Point qa = to_small(query_a, descriptors_a.size());
  const cv::Point qb = to_small(true_b, descriptors_b.size());
  std::vector<float> reference;
  if (given != nullptr) {
    reference = *given;
  } else if (subpixel) {
    DON_ASSIGN_OR_RETURN(reference, model::DescriptorAtFullResolutionPixel(
                                        descriptors_a, query_a.x, query_a.y, scale));
  } else {
    DON_ASSIGN_OR_RETURN(reference, model::DescriptorAt(descriptors_a, qa.x, qa.y));
  }
  DescriptorQueryResult result;
  cv::Mat distance_map;
  if (subpixel) {
    // GraspPoint's matcher (grasp/descriptor_matcher.h) searches the whole image the same way.
    DON_ASSIGN_OR_RETURN(model::SubpixelMatch best,
                         model::FindSubpixelMatch(descriptors_b, reference, scale));
    result.found_b = best.uv;
    distance_map = std::move(best.distance_map);
  } else {
    DON_ASSIGN_OR_RETURN(model::BestMatch best, model::FindBestMatch(descriptors_b, reference));
    result.found_b = cv::Point2d((best.u + 0.5) / scale - 0.5, (best.v + 0.5) / scale - 0.5);
    distance_map = std::move(best.distance_map);
  }
  const float true_distance = distance_map.at<float>(qb);
  const cv::Mat closer = (distance_map < true_distance) & mask_b;
  result.fraction_closer =
      static_cast<double>(cv::countNonZero(closer)) / std::max(1, cv::countNonZero(mask_b));
  result.distance_map = std::move(distance_map);
  return result;
}

namespace {

// One drawn frame pair: query pixels of the object in A with their true matches in B.
struct SampledPair {
  const EvalScene* A = nullptr;
  const EvalScene* B = nullptr;
  int ib = 0;  // the object's instance id in B
  int fa = 0, fb = 0;
  sim::GroundTruthFrame tb;
  std::vector<cv::Point> pixels_b;  // the object's pixels in B
  bool others_visible = false;      // other objects are visible in B
  std::vector<Query> queries;
};

// Draws a pair of frames (from two scenes when `cross`) and up to options.queries_per_pair
// query pixels of `object` in A whose surface point B sees within the visibility tolerance.
// nullopt when the draw is unusable (the caller draws again).
absl::StatusOr<std::optional<SampledPair>> SamplePair(const std::vector<EvalScene>& scenes,
                                                      const std::string& object, bool cross,
                                                      const EvalOptions& options,
                                                      std::mt19937& rng) {
  std::uniform_int_distribution<size_t> pick_scene(0, scenes.size() - 1);
  const size_t sa = pick_scene(rng);
  size_t sb = sa;
  while (cross && sb == sa) sb = pick_scene(rng);
  SampledPair pair;
  pair.A = &scenes[sa];
  pair.B = &scenes[sb];
  const EvalScene& A = *pair.A;
  const EvalScene& B = *pair.B;
  const int ia = InstanceOf(A, object);
  pair.ib = InstanceOf(B, object);
  if (ia == 0 || pair.ib == 0) return std::nullopt;
  std::uniform_int_distribution<size_t> pick_a(0, A.frames.size() - 1),
      pick_b(0, B.frames.size() - 1);
  pair.fa = A.frames[pick_a(rng)];
  pair.fb = B.frames[pick_b(rng)];
  if (sa == sb && pair.fa == pair.fb) return std::nullopt;
  DON_ASSIGN_OR_RETURN(sim::GroundTruthFrame ta,
                       sim::ReadGroundTruthFrame(A.log.ground_truth_dir(), pair.fa));
  DON_ASSIGN_OR_RETURN(pair.tb, sim::ReadGroundTruthFrame(B.log.ground_truth_dir(), pair.fb));
  const sim::GroundTruthFrame& tb = pair.tb;
  // Object pixels and their surface points in B; other objects in B.
  std::vector<cv::Vec3f> surface_b;
  for (int r = 0; r < tb.instance.rows; ++r) {
    for (int c = 0; c < tb.instance.cols; ++c) {
      const int id = tb.instance.at<uint16_t>(r, c);
      if (id == pair.ib) {
        pair.pixels_b.emplace_back(c, r);
        surface_b.push_back(tb.surface_O.at<cv::Vec3f>(r, c));
      } else if (id != 0) {
        pair.others_visible = true;
      }
    }
  }
  std::vector<cv::Point> pixels_a;
  for (int r = 0; r < ta.instance.rows; ++r)
    for (int c = 0; c < ta.instance.cols; ++c)
      if (ta.instance.at<uint16_t>(r, c) == ia) pixels_a.emplace_back(c, r);
  if (pair.pixels_b.size() < 50 || pixels_a.size() < 50) return std::nullopt;
  std::shuffle(pixels_a.begin(), pixels_a.end(), rng);
  const double tolerance2 = options.visibility_tolerance_m * options.visibility_tolerance_m;
  for (size_t k = 0; k < pixels_a.size() && k < 400 &&
                     static_cast<int>(pair.queries.size()) < options.queries_per_pair;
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
    if (best <= tolerance2) pair.queries.push_back({pixels_a[k], pair.pixels_b[best_index], s});
  }
  if (pair.queries.size() < 3) return std::nullopt;
  return pair;
}

void Score(const SampledPair& pair, size_t method, const Query& q, cv::Point2d found,
           EvalReport* report) {
  report->methods[method].Add(ScoreMatch(pair.tb.instance, pair.tb.surface_O, pair.ib,
                                         q.surface_O, cv::Point2d(q.b_true), found),
                              pair.others_visible);
}

// The report's methods (models, feature baselines, then the two trivial baselines) and notes.
EvalReport NewReport(const std::vector<ModelUnderTest>& models,
                     const std::vector<DenseFeatureMatcher>& matchers, const EvalOptions& options,
                     const std::string& object, int full_width, int full_height) {
  EvalReport report;
  report.object = object;
  report.image_diagonal_px = std::hypot(full_width, full_height);
  for (const auto& m : models) report.methods.push_back({m.name});
  for (const auto& matcher : matchers) report.methods.push_back({matcher.Name()});
  report.methods.push_back({"baseline mask centre"});
  report.methods.push_back({"baseline same pixel"});
  report.method_seconds.assign(report.methods.size(), 0.0);
  for (const auto& matcher : matchers) {
    const auto& o = matcher.options();
    report.notes.push_back(absl::StrFormat(
        "%s: %s descriptors (%s, %s) at the query pixel of A and on a %d px grid over all of B "
        "(full resolution), nearest neighbour (%s); up to %.1f px grid quantisation",
        matcher.Name(), o.kind == FeatureKind::kSift ? "OpenCV SIFT" : "OpenCV ORB",
        o.kind == FeatureKind::kSift ? absl::StrFormat("4x4 bins of %.0f px", o.sift_bin_px)
                                     : std::string("31 px patch"),
        o.oriented ? "intensity-centroid orientation" : "upright", o.stride_px,
        o.kind == FeatureKind::kSift ? "L2" : "Hamming", o.stride_px / std::sqrt(2.0)));
  }
  if (options.subpixel) {
    report.notes.push_back(
        "networks: sub-pixel search (query descriptor interpolated bilinearly, best match refined "
        "by a parabola through the squared distances)");
  }
  return report;
}

// What one pair's scoring adds beside the scores: the first query's heatmap panels, the
// descriptor images kept for the figure, and the number of views each multi-view reference used.
struct PairExtras {
  bool heatmap = false;    // collect panels for the pair's first query
  bool keep_descriptors = false;
  std::vector<HeatmapPanel> panels;
  DescriptorSample sample;
  std::vector<double>* reference_views_used = nullptr;
};

// Scores every model on the pair's queries (methods 0..models.size()-1), matching as
// GraspPoint does (MatchDescriptorImages), with multi-view references when asked.
absl::Status ScoreModels(const std::vector<ModelUnderTest>& models, const SampledPair& pair,
                         const cv::Mat& rgb_a, const cv::Mat& rgb_b, const EvalOptions& options,
                         PairExtras* extras, EvalReport* report) {
  const EvalScene& A = *pair.A;
  const int full_width = rgb_a.cols, full_height = rgb_a.rows;
  model::ReferenceViewsOptions reference_options;
  reference_options.max_views = options.reference_views;
  for (size_t m = 0; m < models.size(); ++m) {
    const auto start = std::chrono::steady_clock::now();
    const double scale = static_cast<double>(models[m].image_width) / full_width;
    const cv::Size size(models[m].image_width,
                        static_cast<int>(std::lround(full_height * scale)));
    cv::Mat small_a, small_b, mask_b;
    cv::resize(rgb_a, small_a, size, 0, 0, cv::INTER_AREA);
    cv::resize(rgb_b, small_b, size, 0, 0, cv::INTER_AREA);
    cv::resize(pair.tb.instance == pair.ib, mask_b, size, 0, 0, cv::INTER_NEAREST);
    DON_ASSIGN_OR_RETURN(cv::Mat da, models[m].model->Compute(small_a));
    DON_ASSIGN_OR_RETURN(cv::Mat db, models[m].model->Compute(small_b));
    // Multi-view references (GraspPoint's, model/reference_views.h): A's frames, each
    // described once per pair.
    std::map<int, model::ScaledDescriptors> described;
    const model::FrameDescriptorsFunction describe_frame =
        [&](int frame) -> absl::StatusOr<model::ScaledDescriptors> {
      auto it = described.find(frame);
      if (it == described.end()) {
        DON_ASSIGN_OR_RETURN(cv::Mat rgb, A.log.ReadRgb(frame));
        DON_ASSIGN_OR_RETURN(
            model::ScaledDescriptors d,
            model::DescribeAtModelWidth(*models[m].model, rgb, models[m].image_width));
        it = described.emplace(frame, std::move(d)).first;
      }
      return it->second;
    };
    for (size_t k = 0; k < pair.queries.size(); ++k) {
      const Query& q = pair.queries[k];
      std::vector<float> averaged;
      if (options.reference_views > 1) {
        DON_ASSIGN_OR_RETURN(model::MultiViewReference reference,
                             model::SceneReferenceDescriptor(A.log, pair.fa, q.a, describe_frame,
                                                             reference_options));
        if (m == 0) extras->reference_views_used->push_back(reference.used.size());
        averaged = std::move(reference.descriptor);
      }
      DON_ASSIGN_OR_RETURN(DescriptorQueryResult match,
                           MatchDescriptorImages(da, db, mask_b, scale, q.a, q.b_true,
                                                 options.subpixel,
                                                 averaged.empty() ? nullptr : &averaged));
      Score(pair, m, q, match.found_b, report);
      report->methods[m].fraction_closer.push_back(match.fraction_closer);
      if (extras->heatmap && k == 0) {
        extras->panels.push_back({models[m].name, std::move(match.distance_map), match.found_b});
      }
    }
    report->method_seconds[m] += Seconds(start);
    if (extras->keep_descriptors) {
      if (m == 0) extras->sample.rgb = small_a;
      extras->sample.descriptors.push_back(da);
    }
  }
  return absl::OkStatus();
}

// Scores the dense SIFT / ORB baselines (methods first_method..) on the full-resolution images.
absl::Status ScoreFeatureMatchers(const std::vector<DenseFeatureMatcher>& matchers,
                                  size_t first_method, const SampledPair& pair,
                                  const cv::Mat& rgb_a, const cv::Mat& rgb_b, PairExtras* extras,
                                  EvalReport* report) {
  if (matchers.empty()) return absl::OkStatus();
  std::vector<cv::Point2f> query_pixels, true_pixels;
  for (const Query& q : pair.queries) {
    query_pixels.emplace_back(static_cast<float>(q.a.x), static_cast<float>(q.a.y));
    true_pixels.emplace_back(static_cast<float>(q.b_true.x), static_cast<float>(q.b_true.y));
  }
  for (size_t f = 0; f < matchers.size(); ++f) {
    const auto start = std::chrono::steady_clock::now();
    const size_t method = first_method + f;
    const DenseFeatureMatcher& matcher = matchers[f];
    DON_ASSIGN_OR_RETURN(cv::Mat references, matcher.DescribeAt(rgb_a, query_pixels));
    DON_ASSIGN_OR_RETURN(cv::Mat at_truth, matcher.DescribeAt(rgb_b, true_pixels));
    DON_ASSIGN_OR_RETURN(DescriptorGrid grid, matcher.DescribeGrid(rgb_b));
    DON_ASSIGN_OR_RETURN(std::vector<FeatureMatch> matches, matcher.Match(references, grid));
    // Grid points on the object, for the fraction closer than the true match.
    std::vector<int> object_cells;
    for (int index = 0; index < grid.cols * grid.rows; ++index) {
      const cv::Point2d p = grid.Pixel(index);
      if (pair.tb.instance.at<uint16_t>(static_cast<int>(p.y), static_cast<int>(p.x)) ==
          pair.ib) {
        object_cells.push_back(index);
      }
    }
    for (size_t k = 0; k < pair.queries.size(); ++k) {
      Score(pair, method, pair.queries[k], matches[k].pixel, report);
      const double true_distance = matcher.Distance(references.row(static_cast<int>(k)),
                                                    at_truth.row(static_cast<int>(k)));
      const float* map = matches[k].distance_map.ptr<float>();
      const auto closer = std::count_if(object_cells.begin(), object_cells.end(),
                                        [&](int index) { return map[index] < true_distance; });
      report->methods[method].fraction_closer.push_back(
          object_cells.empty() ? 0.0 : static_cast<double>(closer) / object_cells.size());
      if (extras->heatmap && k == 0) {
        extras->panels.push_back({matcher.Name(),
                                  GridMapToFull(matches[k].distance_map, grid.stride,
                                                rgb_b.size()),
                                  matches[k].pixel});
      }
    }
    report->method_seconds[method] += Seconds(start);
  }
  return absl::OkStatus();
}

// The descriptor figure: one row per kept frame, RGB and each model's descriptor image, one
// colouring per model fitted on all kept frames.
Figure DescriptorFigure(const std::vector<ModelUnderTest>& models,
                        const std::vector<DescriptorSample>& samples) {
  std::vector<DescriptorColoring> colorings;
  for (size_t m = 0; m < models.size(); ++m) {
    std::vector<cv::Mat> images;
    for (const auto& sample : samples) images.push_back(sample.descriptors[m]);
    colorings.push_back(DescriptorColoring::Fit(images));
  }
  std::vector<cv::Mat> rows;
  for (const auto& sample : samples) {
    cv::Mat bgr;
    cv::cvtColor(sample.rgb, bgr, cv::COLOR_RGB2BGR);
    std::vector<cv::Mat> images{bgr};
    std::vector<std::string> captions{"RGB"};
    for (size_t m = 0; m < models.size(); ++m) {
      images.push_back(colorings[m].Render(sample.descriptors[m]));
      const int dim = sample.descriptors[m].channels();
      captions.push_back(
          absl::StrFormat("%s (D=%d%s)", models[m].name, dim, dim > 3 ? ", PCA to 3" : ""));
    }
    rows.push_back(LabelledRow(images, captions, 240));
  }
  cv::Mat figure;
  cv::vconcat(rows, figure);
  return {"descriptors.png", figure};
}

}  // namespace

absl::StatusOr<EvalReport> EvaluateCorrespondences(const std::vector<ModelUnderTest>& models,
                                                   const std::vector<fs::path>& scene_dirs,
                                                   const EvalOptions& options) {
  if (scene_dirs.empty()) return absl::InvalidArgumentError("no evaluation scenes given");
  std::vector<DenseFeatureMatcher> matchers;
  for (const auto& feature : options.feature_baselines) {
    DON_ASSIGN_OR_RETURN(DenseFeatureMatcher matcher, DenseFeatureMatcher::Create(feature));
    matchers.push_back(std::move(matcher));
  }
  std::vector<EvalScene> scenes;
  if (options.reference_views < 1) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "reference_views is %d; it must be >= 1", options.reference_views));
  }
  for (const auto& dir : scene_dirs) {
    DON_ASSIGN_OR_RETURN(EvalScene scene, OpenScene(dir));
    scenes.push_back(std::move(scene));
  }
  std::vector<double> reference_views_used;
  const std::string object =
      !options.object.empty()
          ? options.object
          : (scenes.front().names.empty() ? "" : scenes.front().names.begin()->second);
  if (object.empty() || InstanceOf(scenes.front(), object) == 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("object '", object, "' is not in scene ", scene_dirs.front().string()));
  }
  const bool cross = options.cross_scene && scenes.size() > 1;
  std::mt19937 rng(options.seed);
  EvalReport report =
      NewReport(models, matchers, options, object, scenes.front().log.camera().width(),
                scenes.front().log.camera().height());
  const size_t first_feature = models.size();
  const size_t mask_centre = first_feature + matchers.size(), same_pixel = mask_centre + 1;
  std::vector<DescriptorSample> descriptor_samples;

  int attempts = 0;
  while (report.pairs < options.pairs && attempts++ < options.pairs * 20) {
    DON_ASSIGN_OR_RETURN(std::optional<SampledPair> pair,
                         SamplePair(scenes, object, cross, options, rng));
    if (!pair) continue;
    const int pair_index = report.pairs++;
    report.queries += static_cast<int>(pair->queries.size());

    // Trivial baselines.
    cv::Point2d centre(0, 0);
    for (const auto& p : pair->pixels_b) centre += cv::Point2d(p.x, p.y);
    centre *= 1.0 / pair->pixels_b.size();
    for (const Query& q : pair->queries) {
      Score(*pair, mask_centre, q, centre, &report);
      Score(*pair, same_pixel, q, cv::Point2d(q.a), &report);
    }
    DON_ASSIGN_OR_RETURN(cv::Mat rgb_a, pair->A->log.ReadRgb(pair->fa));
    DON_ASSIGN_OR_RETURN(cv::Mat rgb_b, pair->B->log.ReadRgb(pair->fb));
    PairExtras extras;
    extras.heatmap = pair_index < options.heatmap_queries;
    extras.keep_descriptors = pair_index < options.descriptor_frames;
    extras.reference_views_used = &reference_views_used;
    DON_RETURN_IF_ERROR(ScoreModels(models, *pair, rgb_a, rgb_b, options, &extras, &report));
    if (!models.empty() && extras.keep_descriptors) {
      descriptor_samples.push_back(std::move(extras.sample));
    }
    DON_RETURN_IF_ERROR(
        ScoreFeatureMatchers(matchers, first_feature, *pair, rgb_a, rgb_b, &extras, &report));
    if (extras.heatmap && !extras.panels.empty()) {
      const Query& q = pair->queries.front();
      report.figures.push_back({absl::StrFormat("heatmap_%02d.png", pair_index),
                                DrawMatchHeatmap(rgb_a, cv::Point2d(q.a), rgb_b,
                                                 cv::Point2d(q.b_true), extras.panels)});
    }
  }
  if (options.reference_views > 1) {
    const double mean_views =
        reference_views_used.empty()
            ? 0.0
            : std::accumulate(reference_views_used.begin(), reference_views_used.end(), 0.0) /
                  reference_views_used.size();
    report.notes.push_back(absl::StrFormat(
        "networks: reference descriptors averaged over up to %d views of scene A that see the "
        "query's point (%.1f on average over %d queries)",
        options.reference_views, mean_views, static_cast<int>(reference_views_used.size())));
  }
  if (report.pairs == 0) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "found no frame pair where '%s' is visible in both frames with matching surface points",
        object));
  }
  if (!descriptor_samples.empty()) {
    report.figures.push_back(DescriptorFigure(models, descriptor_samples));
  }
  return report;
}

absl::StatusOr<std::vector<fs::path>> WritePlots(const EvalReport& report, const fs::path& dir) {
  std::error_code error;
  fs::create_directories(dir, error);
  if (error) {
    return absl::PermissionDeniedError(
        absl::StrCat("cannot create ", dir.string(), ": ", error.message()));
  }
  std::vector<CdfCurve> curves;
  for (const auto& m : report.methods) {
    CdfCurve curve{m.method, {}};
    for (double e : m.errors_px) curve.normalized_errors.push_back(e / report.image_diagonal_px);
    curves.push_back(std::move(curve));
  }
  std::vector<Figure> figures{
      {"cdf.png", DrawCdfPlot(curves, absl::StrFormat("%s: %d pairs, %d queries (diagonal %.0f px)",
                                                      report.object, report.pairs, report.queries,
                                                      report.image_diagonal_px))}};
  figures.insert(figures.end(), report.figures.begin(), report.figures.end());
  std::vector<fs::path> written;
  for (const auto& figure : figures) {
    const fs::path path = dir / figure.name;
    bool ok = false;
    try {
      ok = cv::imwrite(path.string(), figure.bgr);
    } catch (const cv::Exception& e) {
      return absl::InternalError(absl::StrCat("writing ", path.string(), ": ", e.what()));
    }
    if (!ok) return absl::PermissionDeniedError(absl::StrCat("cannot write ", path.string()));
    written.push_back(path);
  }
  return written;
}

}  // namespace don::eval
