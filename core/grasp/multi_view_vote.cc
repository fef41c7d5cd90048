#include "core/grasp/multi_view_vote.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <optional>

#include "absl/strings/str_format.h"
#include "opencv2/imgproc.hpp"

namespace don::grasp {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

struct Cell {
  int x = 0;
  int y = 0;
  float cost = 0;
};

// Full-resolution pixel <-> cost-map cell coordinates.
Eigen::Vector2d ToCell(const Eigen::Vector2d& uv, double scale) {
  return (uv.array() + 0.5) * scale - 0.5;
}
Eigen::Vector2d ToPixel(const Eigen::Vector2d& cell, double scale) {
  return (cell.array() + 0.5) / scale - 0.5;
}

// The view's lowest local minima under the threshold, at least `separation` cells apart.
std::vector<Cell> LocalMinima(const cv::Mat& cost, double threshold, int separation, int count) {
  cv::Mat neighbourhood_min;
  const int radius = std::max(1, separation);
  cv::erode(cost, neighbourhood_min, cv::Mat::ones(2 * radius + 1, 2 * radius + 1, CV_8U));
  std::vector<Cell> minima;
  for (int y = 0; y < cost.rows; ++y) {
    const float* c = cost.ptr<float>(y);
    const float* m = neighbourhood_min.ptr<float>(y);
    for (int x = 0; x < cost.cols; ++x) {
      if (std::isfinite(c[x]) && c[x] <= threshold && c[x] <= m[x]) minima.push_back({x, y, c[x]});
    }
  }
  std::sort(minima.begin(), minima.end(),
            [](const Cell& a, const Cell& b) { return a.cost < b.cost; });
  std::vector<Cell> kept;
  for (const Cell& cell : minima) {
    if (static_cast<int>(kept.size()) >= count) break;
    const bool apart = std::none_of(kept.begin(), kept.end(), [&](const Cell& k) {
      return std::hypot(k.x - cell.x, k.y - cell.y) < separation;
    });
    if (apart) kept.push_back(cell);
  }
  return kept;
}

// The lowest cost within `radius` cells of `centre` (cell coordinates); cost +inf if none.
Cell LowestNear(const cv::Mat& cost, const Eigen::Vector2d& centre, double radius) {
  Cell best{-1, -1, std::numeric_limits<float>::infinity()};
  const int x0 = std::max(0, static_cast<int>(std::floor(centre.x() - radius)));
  const int x1 = std::min(cost.cols - 1, static_cast<int>(std::ceil(centre.x() + radius)));
  const int y0 = std::max(0, static_cast<int>(std::floor(centre.y() - radius)));
  const int y1 = std::min(cost.rows - 1, static_cast<int>(std::ceil(centre.y() + radius)));
  for (int y = y0; y <= y1; ++y) {
    const float* c = cost.ptr<float>(y);
    for (int x = x0; x <= x1; ++x) {
      if (std::hypot(x - centre.x(), y - centre.y()) > radius + 1e-9) continue;
      if (c[x] < best.cost) best = {x, y, c[x]};
    }
  }
  return best;
}

// The surface normal at pixel uv of the view, from the depth `offset` pixels to each side,
// turned towards the camera; none where any of the four has no depth.
std::optional<Eigen::Vector3d> SurfaceNormal(const VoteView& view,
                                             const geometry::PinholeCamera& camera,
                                             const DepthAtMatchOptions& depth_options,
                                             const Eigen::Vector2d& uv, double offset) {
  auto at = [&](double du, double dv) -> std::optional<Eigen::Vector3d> {
    const Eigen::Vector2d q = uv + Eigen::Vector2d(du, dv);
    if (!camera.Contains(q)) return std::nullopt;
    auto point = DepthAtMatch(view.depth_mm, camera, view.X_WC, q, depth_options);
    if (!point.ok()) return std::nullopt;
    return point->p_W;
  };
  const auto right = at(offset, 0), left = at(-offset, 0), down = at(0, offset),
             up = at(0, -offset);
  if (!right || !left || !down || !up) return std::nullopt;
  Eigen::Vector3d n = (*right - *left).cross(*down - *up);
  if (!(n.norm() > 1e-12)) return std::nullopt;
  n.normalize();
  const Eigen::Vector3d centre = 0.25 * (*right + *left + *down + *up);
  if (n.dot(view.X_WC.translation() - centre) < 0) n = -n;
  return n;
}

struct ViewVote {
  double vote = 0;
  Cell cell;  // the lowest-cost cell near the projection
  Eigen::Vector2d projection = Eigen::Vector2d::Zero();
  bool supports = false;  // the view's own best match lies near the projection
  bool sees = false;
};

// View j's vote for p_W (vote 0 when it does not see the point).
ViewVote Vote(const VoteView& view, const std::vector<Cell>& minima,
              const geometry::PinholeCamera& camera, double threshold,
              const DepthAtMatchOptions& depth_options, const MultiViewVoteOptions& options,
              const Eigen::Vector3d& p_W, const std::optional<Eigen::Vector3d>& normal_W) {
  ViewVote out;
  if (view.cost_map.empty()) return out;
  const Eigen::Vector3d p_C = view.X_WC.inverse() * p_W;
  if (!(p_C.z() > 0)) return out;
  out.projection = camera.Project(p_C);
  if (!camera.Contains(out.projection)) return out;
  auto seen = DepthAtMatch(view.depth_mm, camera, view.X_WC, out.projection, depth_options);
  if (seen.ok() && seen->depth_m < p_C.z() - options.occlusion_margin_m) return out;  // hidden
  if (options.skip_back_faces && normal_W &&
      normal_W->dot(view.X_WC.translation() - p_W) < 0) {
    return out;  // sees the other side of the surface (the inside of a thin wall)
  }
  out.sees = true;
  out.cell = LowestNear(view.cost_map, ToCell(out.projection, view.cost_map_scale),
                        options.search_radius_px * view.cost_map_scale);
  if (std::isfinite(out.cell.cost)) out.vote = std::max(0.0, threshold - out.cell.cost);
  // Support: the view's own lowest minimum (its best match under the threshold) lies near the
  // projection.
  if (!minima.empty()) {
    const Eigen::Vector2d best =
        ToPixel(Eigen::Vector2d(minima.front().x, minima.front().y), view.cost_map_scale);
    out.supports = (best - out.projection).norm() <= options.support_radius_px;
  }
  return out;
}

}  // namespace

absl::StatusOr<MultiViewVote> VoteForPoint(const std::vector<VoteView>& views,
                                           const geometry::PinholeCamera& camera,
                                           double threshold,
                                           const DepthAtMatchOptions& depth_options,
                                           const MultiViewVoteOptions& options,
                                           const std::vector<Eigen::Vector3d>& excluded_W,
                                           double exclusion_radius_m) {
  if (!(exclusion_radius_m >= 0)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("vote exclusion radius %g must be >= 0", exclusion_radius_m));
  }
  if (!(threshold > 0)) {
    return absl::InvalidArgumentError(absl::StrFormat("vote threshold %g must be > 0", threshold));
  }
  if (options.candidates_per_view <= 0 || !(options.candidate_separation_px >= 0) ||
      !(options.search_radius_px >= 0) || !(options.support_radius_px >= 0) ||
      !(options.occlusion_margin_m >= 0) || !(options.normal_offset_px > 0)) {
    return absl::InvalidArgumentError(
        "vote options: candidates_per_view and normal_offset_px must be > 0, the radii and "
        "margin >= 0");
  }
  for (size_t j = 0; j < views.size(); ++j) {
    const VoteView& view = views[j];
    if (view.depth_mm.type() != CV_16UC1 || view.depth_mm.cols != camera.width() ||
        view.depth_mm.rows != camera.height()) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "vote view %d: depth must be CV_16UC1 of %dx%d", j, camera.width(), camera.height()));
    }
    if (!view.cost_map.empty() &&
        (view.cost_map.type() != CV_32FC1 || !(view.cost_map_scale > 0))) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "vote view %d: cost map must be CV_32FC1 with a scale > 0", j));
    }
  }

  // Candidates: each view's cost minima, lifted to 3D.
  std::vector<VoteCandidate> candidates;
  std::vector<std::vector<Cell>> minima(views.size());
  for (size_t j = 0; j < views.size(); ++j) {
    const VoteView& view = views[j];
    if (view.cost_map.empty()) continue;
    const int separation =
        static_cast<int>(std::lround(options.candidate_separation_px * view.cost_map_scale));
    minima[j] = LocalMinima(view.cost_map, threshold, separation, options.candidates_per_view);
    for (const Cell& cell : minima[j]) {
      const Eigen::Vector2d uv = ToPixel(Eigen::Vector2d(cell.x, cell.y), view.cost_map_scale);
      if (!camera.Contains(uv)) continue;
      auto point = DepthAtMatch(view.depth_mm, camera, view.X_WC, uv, depth_options);
      if (!point.ok()) continue;  // no depth there: the other views' candidates may cover it
      if (std::any_of(excluded_W.begin(), excluded_W.end(), [&](const Eigen::Vector3d& p) {
            return (p - point->p_W).norm() <= exclusion_radius_m;
          })) {
        continue;  // a point already tried
      }
      VoteCandidate candidate;
      candidate.p_W = point->p_W;
      candidate.normal_W = SurfaceNormal(view, camera, depth_options, uv, options.normal_offset_px);
      candidate.source_view = static_cast<int>(j);
      candidates.push_back(candidate);
    }
  }
  if (candidates.empty()) {
    return absl::NotFoundError(
        excluded_W.empty()
            ? "vote: no cost minimum under the threshold with valid depth"
            : "vote: no cost minimum under the threshold with valid depth away from the points "
              "already tried");
  }

  // Score every candidate by every view.
  MultiViewVote result;
  result.candidates = static_cast<int>(candidates.size());
  double best_score = -1;
  std::vector<ViewVote> best_votes;  // the winner's, per view
  std::vector<ViewVote> votes(views.size());
  for (VoteCandidate& candidate : candidates) {
    int seeing = 0;
    for (size_t j = 0; j < views.size(); ++j) {
      votes[j] = Vote(views[j], minima[j], camera, threshold, depth_options, options,
                      candidate.p_W, candidate.normal_W);
      candidate.score += votes[j].vote;
      candidate.voting_views += votes[j].vote > 0;
      candidate.supporting_views += votes[j].supports;
      seeing += votes[j].sees;
    }
    if (options.mean_score) candidate.score /= std::max(2, seeing);
    if (candidate.score > best_score) {
      best_score = candidate.score;
      result.best = candidate;
      best_votes = votes;
    }
  }

  // The pixels to triangulate: every voting view's.
  result.uv.assign(views.size(), std::nullopt);
  result.cost.assign(views.size(), kInf);
  for (size_t j = 0; j < views.size(); ++j) {
    const ViewVote& vote = best_votes[j];
    if (!(vote.vote > 0)) continue;
    result.cost[j] = vote.cell.cost;
    const auto& best_uv = views[j].best_uv;
    if (best_uv && (*best_uv - vote.projection).norm() <= options.search_radius_px) {
      result.uv[j] = *best_uv;
    } else {
      result.uv[j] = ToPixel(Eigen::Vector2d(vote.cell.x, vote.cell.y), views[j].cost_map_scale);
    }
  }
  return result;
}

}  // namespace don::grasp
