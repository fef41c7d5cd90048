#include "core/eval/descriptor_scatter.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <random>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "core/common/status_macros.h"
#include "core/scene/scene_log.h"
#include "opencv2/imgproc.hpp"

namespace don::eval {
namespace fs = std::filesystem;

namespace {

// Distinct BGR colours (Tableau 10), as in plots.cc.
const cv::Scalar kPalette[] = {{180, 119, 31},  {14, 127, 255}, {44, 160, 44},   {40, 39, 214},
                               {189, 103, 148}, {75, 86, 140},  {194, 119, 227}, {127, 127, 127},
                               {34, 189, 188},  {207, 190, 23}};
const cv::Scalar kBackgroundColour(190, 190, 190);

}  // namespace

std::pair<double, double> NearestNeighbourAgreement(const std::vector<ScatterGroup>& groups) {
  std::vector<const float*> rows;
  std::vector<int> labels, frames;
  std::vector<int> counts;
  int dim = 0, next_own_frame = -1;
  for (size_t g = 0; g < groups.size(); ++g) {
    if (groups[g].background) continue;
    const cv::Mat& d = groups[g].descriptors;
    const bool has_frames = static_cast<int>(groups[g].frame_ids.size()) == d.rows;
    dim = d.cols;
    counts.push_back(d.rows);
    for (int r = 0; r < d.rows; ++r) {
      rows.push_back(d.ptr<float>(r));
      labels.push_back(static_cast<int>(counts.size()) - 1);
      frames.push_back(has_frames ? groups[g].frame_ids[r] : next_own_frame--);
    }
  }
  const size_t n = rows.size();
  if (n < 2) return {NAN, NAN};
  size_t agree = 0, counted = 0;
  for (size_t i = 0; i < n; ++i) {
    float best = std::numeric_limits<float>::infinity();
    int best_label = -1;
    for (size_t j = 0; j < n; ++j) {
      if (j == i || frames[j] == frames[i]) continue;
      float d2 = 0;
      for (int k = 0; k < dim; ++k) {
        const float diff = rows[i][k] - rows[j][k];
        d2 += diff * diff;
      }
      if (d2 < best) {
        best = d2;
        best_label = labels[j];
      }
    }
    if (best_label == labels[i]) ++agree;
    if (best_label >= 0) ++counted;
  }
  if (counted == 0) return {NAN, NAN};
  double chance = 0;
  for (int c : counts) chance += (static_cast<double>(c) / n) * (static_cast<double>(c) / n);
  return {static_cast<double>(agree) / counted, chance};
}

absl::StatusOr<DescriptorScatter> SampleDescriptorScatter(
    const model::DescriptorModel& model, const std::vector<fs::path>& scenes,
    const ScatterOptions& options) {
  if (options.frames_per_scene < 1 || options.pixels_per_object < 1 || options.image_width < 8 ||
      options.background_pixels < 0) {
    return absl::InvalidArgumentError(
        "scatter: frames_per_scene and pixels_per_object must be >= 1, image_width >= 8");
  }
  // Scenes grouped by their (single) object label.
  std::map<std::string, std::vector<scene::SceneLog>> by_label;
  std::vector<std::string> label_order;
  for (const fs::path& dir : scenes) {
    DON_ASSIGN_OR_RETURN(scene::SceneLog log, scene::SceneLog::Open(dir));
    absl::StatusOr<std::vector<std::string>> labels = log.ReadObjectLabels();
    if (!labels.ok() || labels->empty()) {
      return absl::InvalidArgumentError(absl::StrCat(
          "scene ", dir.string(), " has no object label (", log.scene_info_path().string(),
          "); the scatter groups pixels by object"));
    }
    if (labels->size() != 1) {
      return absl::InvalidArgumentError(absl::StrCat(
          "scene ", dir.string(), " holds several objects (", absl::StrJoin(*labels, ", "),
          "); the scatter needs single-object scenes"));
    }
    if (!by_label.count(labels->front())) label_order.push_back(labels->front());
    by_label[labels->front()].push_back(std::move(log));
  }
  if (label_order.size() < 2) {
    return absl::InvalidArgumentError(
        absl::StrCat("scatter: the scenes show only one object (", label_order.front(),
                     "); give scenes of at least two"));
  }

  DescriptorScatter result;
  result.dim = model.descriptor_dim();
  std::mt19937_64 rng(options.seed);
  cv::Mat background_rows;
  std::vector<int> background_frames;
  int frame_id = 0;
  const int background_per_frame =
      options.background_pixels == 0
          ? 0
          : std::max(1, options.background_pixels /
                            static_cast<int>(scenes.size() * options.frames_per_scene));
  for (const std::string& label : label_order) {
    ScatterGroup group;
    group.label = label;
    const auto& logs = by_label[label];
    const int frames_total = static_cast<int>(logs.size()) * options.frames_per_scene;
    const int per_frame = std::max(1, (options.pixels_per_object + frames_total - 1) / frames_total);
    for (const scene::SceneLog& log : logs) {
      std::vector<int> indices;
      for (int index : log.FrameIndices()) {
        if (log.HasImages(index) && log.HasMask(index)) indices.push_back(index);
      }
      if (indices.empty()) {
        return absl::InvalidArgumentError(absl::StrCat(
            "scene ", log.scene_dir().string(), " has no frames with object masks; run don process"));
      }
      const int frames = std::min<int>(options.frames_per_scene, indices.size());
      for (int f = 0; f < frames; ++f) {
        const int index = indices[(f * indices.size()) / frames];
        DON_ASSIGN_OR_RETURN(cv::Mat rgb, log.ReadRgb(index));
        DON_ASSIGN_OR_RETURN(cv::Mat mask, log.ReadMask(index));
        const cv::Size size(options.image_width,
                            std::max(8, static_cast<int>(std::lround(
                                            options.image_width * rgb.rows / double(rgb.cols)))));
        cv::Mat small_rgb, small_mask;
        cv::resize(rgb, small_rgb, size, 0, 0, cv::INTER_AREA);
        cv::resize(mask, small_mask, size, 0, 0, cv::INTER_NEAREST);
        std::vector<cv::Point> on, off;
        for (int v = 0; v < size.height; ++v) {
          for (int u = 0; u < size.width; ++u) {
            (small_mask.at<uint8_t>(v, u) ? on : off).emplace_back(u, v);
          }
        }
        if (on.empty()) continue;
        DON_ASSIGN_OR_RETURN(cv::Mat descriptors, model.Compute(small_rgb));
        auto take = [&](std::vector<cv::Point>& pool, int count, cv::Mat* rows,
                        std::vector<int>* frame_ids) {
          std::shuffle(pool.begin(), pool.end(), rng);
          for (int i = 0; i < std::min<int>(count, pool.size()); ++i) {
            const float* d = descriptors.ptr<float>(pool[i].y) + pool[i].x * result.dim;
            rows->push_back(cv::Mat(1, result.dim, CV_32F, const_cast<float*>(d)).clone());
            frame_ids->push_back(frame_id);
          }
        };
        take(on, per_frame, &group.descriptors, &group.frame_ids);
        if (background_per_frame > 0) {
          take(off, background_per_frame, &background_rows, &background_frames);
        }
        ++frame_id;
      }
    }
    if (group.descriptors.rows == 0) {
      return absl::InvalidArgumentError(
          absl::StrCat("object ", label, ": every sampled frame has an empty mask"));
    }
    if (group.descriptors.rows > options.pixels_per_object) {
      group.descriptors = group.descriptors.rowRange(0, options.pixels_per_object).clone();
      group.frame_ids.resize(options.pixels_per_object);
    }
    result.groups.push_back(std::move(group));
  }
  if (background_rows.rows > 0) {
    ScatterGroup background;
    background.label = "background";
    background.background = true;
    background.descriptors = background_rows;
    background.frame_ids = background_frames;
    result.groups.push_back(std::move(background));
  }
  std::tie(result.nn_same_object, result.chance) = NearestNeighbourAgreement(result.groups);
  if (result.dim > 2) {
    cv::Mat all;
    for (const auto& g : result.groups) all.push_back(g.descriptors);
    cv::PCA pca(all, cv::Mat(), cv::PCA::DATA_AS_ROW, 2);
    result.projection_mean = pca.mean.clone();
    result.projection_basis = pca.eigenvectors.clone();
  }
  return result;
}

cv::Mat DrawDescriptorScatter(const DescriptorScatter& scatter, const std::string& title) {
  // 2-D coordinates of every sample.
  std::vector<cv::Mat> xy(scatter.groups.size());
  for (size_t g = 0; g < scatter.groups.size(); ++g) {
    const cv::Mat& d = scatter.groups[g].descriptors;
    if (scatter.dim > 2) {
      cv::Mat centred = d - cv::repeat(scatter.projection_mean, d.rows, 1);
      xy[g] = centred * scatter.projection_basis.t();
    } else if (scatter.dim == 2) {
      xy[g] = d.clone();
    } else {
      xy[g] = cv::Mat::zeros(d.rows, 2, CV_32F);
      d.col(0).copyTo(xy[g].col(0));
    }
  }
  float lo[2] = {std::numeric_limits<float>::max(), std::numeric_limits<float>::max()};
  float hi[2] = {std::numeric_limits<float>::lowest(), std::numeric_limits<float>::lowest()};
  for (const cv::Mat& m : xy) {
    for (int r = 0; r < m.rows; ++r) {
      for (int k = 0; k < 2; ++k) {
        lo[k] = std::min(lo[k], m.at<float>(r, k));
        hi[k] = std::max(hi[k], m.at<float>(r, k));
      }
    }
  }
  // Equal scale on both axes, with a margin.
  const float span = std::max({hi[0] - lo[0], hi[1] - lo[1], 1e-6f}) * 1.1f;
  const float cx = 0.5f * (lo[0] + hi[0]), cy = 0.5f * (lo[1] + hi[1]);
  const int left = 70, top = 60, side = 600, legend = 300, bottom = 70;
  cv::Mat canvas(top + side + bottom, left + side + legend, CV_8UC3, cv::Scalar(255, 255, 255));
  auto to_px = [&](float x, float y) {
    return cv::Point(static_cast<int>(left + ((x - cx) / span + 0.5f) * side),
                     static_cast<int>(top + (0.5f - (y - cy) / span) * side));
  };
  cv::rectangle(canvas, cv::Point(left, top), cv::Point(left + side, top + side),
                cv::Scalar(0, 0, 0), 1);
  for (int i = 0; i <= 4; ++i) {
    const float x = cx - span / 2 + span * i / 4, y = cy - span / 2 + span * i / 4;
    const cv::Point px = to_px(x, cy - span / 2), py = to_px(cx - span / 2, y);
    cv::putText(canvas, absl::StrFormat("%.2f", x), px + cv::Point(-18, 22),
                cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
    cv::putText(canvas, absl::StrFormat("%.2f", y), py + cv::Point(-60, 5),
                cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  }
  const std::string x_axis = scatter.dim > 2 ? "principal component 1" : "descriptor[0]";
  const std::string y_axis = scatter.dim > 2 ? "principal component 2" : "descriptor[1]";
  cv::putText(canvas, x_axis + "  (vertical: " + y_axis + ")",
              cv::Point(left, top + side + 55), cv::FONT_HERSHEY_SIMPLEX, 0.55,
              cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  cv::putText(canvas, title, cv::Point(left, 35), cv::FONT_HERSHEY_SIMPLEX, 0.65,
              cv::Scalar(0, 0, 0), 2, cv::LINE_AA);
  int colour_index = 0;
  std::vector<cv::Scalar> colours(scatter.groups.size());
  for (size_t g = 0; g < scatter.groups.size(); ++g) {
    colours[g] = scatter.groups[g].background ? kBackgroundColour : kPalette[colour_index++ % 10];
  }
  // Background first; the objects' samples in one shuffled order, so that no object hides the
  // others where they overlap.
  std::vector<std::pair<size_t, int>> order;
  for (size_t g = 0; g < scatter.groups.size(); ++g) {
    if (!scatter.groups[g].background) continue;
    for (int r = 0; r < xy[g].rows; ++r) order.emplace_back(g, r);
  }
  const size_t first_object = order.size();
  for (size_t g = 0; g < scatter.groups.size(); ++g) {
    if (scatter.groups[g].background) continue;
    for (int r = 0; r < xy[g].rows; ++r) order.emplace_back(g, r);
  }
  std::mt19937 shuffle_rng(1);
  std::shuffle(order.begin() + first_object, order.end(), shuffle_rng);
  for (const auto& [g, r] : order) {
    cv::circle(canvas, to_px(xy[g].at<float>(r, 0), xy[g].at<float>(r, 1)), 2, colours[g],
               cv::FILLED, cv::LINE_AA);
  }
  int y = top + 20;
  for (size_t g = 0; g < scatter.groups.size(); ++g) {
    cv::circle(canvas, cv::Point(left + side + 30, y - 5), 6, colours[g], cv::FILLED, cv::LINE_AA);
    cv::putText(canvas,
                absl::StrFormat("%s (%d px)", scatter.groups[g].label,
                                scatter.groups[g].descriptors.rows),
                cv::Point(left + side + 45, y), cv::FONT_HERSHEY_SIMPLEX, 0.5,
                cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
    y += 26;
  }
  y += 10;
  cv::putText(canvas, absl::StrFormat("D = %d", scatter.dim), cv::Point(left + side + 20, y),
              cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  y += 24;
  cv::putText(canvas, absl::StrFormat("1-NN same object: %.3f", scatter.nn_same_object),
              cv::Point(left + side + 20, y), cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(0, 0, 0),
              1, cv::LINE_AA);
  y += 24;
  cv::putText(canvas, absl::StrFormat("(chance %.3f)", scatter.chance),
              cv::Point(left + side + 20, y), cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(0, 0, 0),
              1, cv::LINE_AA);
  return canvas;
}

}  // namespace don::eval
