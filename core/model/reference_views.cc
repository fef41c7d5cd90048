#include "core/model/reference_views.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "absl/strings/str_format.h"
#include "core/common/status_macros.h"
#include "core/model/best_match.h"

namespace don::model {
namespace {

absl::Status CheckDepth(const ReferenceView& view, int index) {
  const geometry::PinholeCamera& camera = view.camera;
  if (view.depth_mm.type() != CV_16UC1 || view.depth_mm.cols != camera.width() ||
      view.depth_mm.rows != camera.height()) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "reference view %d: depth image %dx%d of type %d; expected CV_16UC1 of the camera's "
        "%dx%d",
        index, view.depth_mm.cols, view.depth_mm.rows, view.depth_mm.type(), camera.width(),
        camera.height()));
  }
  return absl::OkStatus();
}

// Evenly spaced picks of `count` out of `n` (n >= count >= 1), always including 0.
std::vector<size_t> Spread(size_t n, size_t count) {
  std::vector<size_t> picks;
  for (size_t i = 0; i < count; ++i) picks.push_back(i * n / count);
  return picks;
}

// FAILED_PRECONDITION when some depth within options.edge_radius_px of `pixel` is nearer than
// the pixel's own (non-zero) depth by more than options.max_edge_jump_m: the pixel is on the far
// side of a silhouette. (On the near side, its depth is the surface the click is on.)
absl::Status CheckNotBehindAnEdge(const cv::Mat& depth_mm, cv::Point pixel,
                                  const ReferenceViewsOptions& options) {
  const int r = options.edge_radius_px;
  const int own = depth_mm.at<uint16_t>(pixel);
  int nearest = own;
  for (int y = std::max(0, pixel.y - r); y <= std::min(depth_mm.rows - 1, pixel.y + r); ++y) {
    for (int x = std::max(0, pixel.x - r); x <= std::min(depth_mm.cols - 1, pixel.x + r); ++x) {
      const int d = depth_mm.at<uint16_t>(y, x);
      if (d > 0) nearest = std::min(nearest, d);
    }
  }
  if ((own - nearest) * 1e-3 > options.max_edge_jump_m) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "the reference pixel (%d, %d) is behind a depth edge (its depth %d mm, %d mm within %d "
        "px)",
        pixel.x, pixel.y, own, nearest, r));
  }
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<std::vector<ReferenceProjection>> ProjectIntoViews(
    const std::vector<ReferenceView>& views, int clicked, const Eigen::Vector3d& p_W,
    const ReferenceViewsOptions& options) {
  std::vector<ReferenceProjection> seen;
  for (int k = 0; k < static_cast<int>(views.size()); ++k) {
    if (k == clicked) continue;
    const ReferenceView& view = views[k];
    DON_RETURN_IF_ERROR(CheckDepth(view, k));
    const Eigen::Vector3d p_C = view.X_WC.inverse() * p_W;
    if (p_C.z() <= 1e-6) continue;
    const Eigen::Vector2d uv = view.camera.Project(p_C);
    const int b = options.border_px;
    if (!(uv.x() >= b && uv.y() >= b && uv.x() <= view.camera.width() - 1 - b &&
          uv.y() <= view.camera.height() - 1 - b)) {
      continue;
    }
    const uint16_t depth =
        view.depth_mm.at<uint16_t>(static_cast<int>(std::lround(uv.y())),
                                   static_cast<int>(std::lround(uv.x())));
    if (depth == 0) continue;
    if (std::abs(depth * 1e-3 - p_C.z()) > options.occlusion_tolerance_m) continue;
    seen.push_back({k, uv});
  }
  return seen;
}

absl::StatusOr<MultiViewReference> MultiViewReferenceDescriptor(
    const std::vector<ReferenceView>& views, const ViewDescriptorsFunction& describe_view,
    int clicked, cv::Point pixel, const ReferenceViewsOptions& options) {
  if (clicked < 0 || clicked >= static_cast<int>(views.size())) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "clicked view %d outside the %d reference views", clicked, views.size()));
  }
  if (options.max_views < 1) {
    return absl::InvalidArgumentError(
        absl::StrFormat("max_views is %d; it must be >= 1", options.max_views));
  }
  if (!(options.occlusion_tolerance_m > 0) || options.border_px < 0 ||
      options.edge_radius_px < 0 || options.edge_radius_px > 32 ||
      !(options.max_edge_jump_m > 0) || !(options.max_distance_to_clicked >= 0)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "occlusion_tolerance_m %g and max_edge_jump_m %g must be > 0, border_px %d >= 0, "
        "edge_radius_px %d in [0, 32], max_distance_to_clicked %g >= 0",
        options.occlusion_tolerance_m, options.max_edge_jump_m, options.border_px,
        options.edge_radius_px, options.max_distance_to_clicked));
  }
  const ReferenceView& view = views[clicked];
  DON_RETURN_IF_ERROR(CheckDepth(view, clicked));
  if (pixel.x < 0 || pixel.y < 0 || pixel.x >= view.camera.width() ||
      pixel.y >= view.camera.height()) {
    return absl::InvalidArgumentError(
        absl::StrFormat("pixel (%d, %d) outside the %dx%d reference image", pixel.x, pixel.y,
                        view.camera.width(), view.camera.height()));
  }
  const uint16_t depth = view.depth_mm.at<uint16_t>(pixel);
  if (depth == 0) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "the reference view has no depth at pixel (%d, %d)", pixel.x, pixel.y));
  }
  DON_RETURN_IF_ERROR(CheckNotBehindAnEdge(view.depth_mm, pixel, options));
  MultiViewReference result;
  const Eigen::Vector2d uv_clicked(pixel.x, pixel.y);
  result.p_W = view.X_WC * view.camera.BackProject(uv_clicked, depth * 1e-3);
  DON_ASSIGN_OR_RETURN(const std::vector<ReferenceProjection> others,
                       ProjectIntoViews(views, clicked, result.p_W, options));
  result.visible = static_cast<int>(others.size()) + 1;
  result.used.push_back({clicked, uv_clicked});
  const size_t extra = std::min<size_t>(others.size(), options.max_views - 1);
  if (extra > 0) {
    // Spread over the clicked view and the others; the clicked view is pick 0.
    for (size_t pick : Spread(others.size() + 1, extra + 1)) {
      if (pick > 0) result.used.push_back(others[pick - 1]);
    }
  }
  std::vector<double> sum;
  std::vector<float> clicked_descriptor;
  std::vector<ReferenceProjection> agreed;
  for (ReferenceProjection& projection : result.used) {
    DON_ASSIGN_OR_RETURN(const ScaledDescriptors described, describe_view(projection.view));
    const double s = described.scale;
    DON_ASSIGN_OR_RETURN(const std::vector<float> d,
                         DescriptorAtSubpixel(described.descriptors,
                                              (projection.uv.x() + 0.5) * s - 0.5,
                                              (projection.uv.y() + 0.5) * s - 0.5));
    if (sum.empty()) sum.assign(d.size(), 0.0);
    if (d.size() != sum.size()) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "reference view %d has %d-dimensional descriptors, view %d %d", projection.view,
          d.size(), clicked, sum.size()));
    }
    if (clicked_descriptor.empty()) clicked_descriptor = d;
    double squared = 0;
    for (size_t i = 0; i < d.size(); ++i) {
      squared += (d[i] - clicked_descriptor[i]) * (d[i] - clicked_descriptor[i]);
    }
    projection.distance_to_clicked = std::sqrt(squared);
    if (options.max_distance_to_clicked > 0 &&
        projection.distance_to_clicked > options.max_distance_to_clicked) {
      result.disagreed.push_back(projection);
      continue;
    }
    for (size_t i = 0; i < d.size(); ++i) sum[i] += d[i];
    agreed.push_back(projection);
  }
  result.used = std::move(agreed);
  result.descriptor.resize(sum.size());
  for (size_t i = 0; i < sum.size(); ++i) {
    result.descriptor[i] = static_cast<float>(sum[i] / result.used.size());
  }
  return result;
}

absl::StatusOr<MultiViewReference> SceneReferenceDescriptor(
    const scene::SceneLog& log, int frame, cv::Point pixel,
    const FrameDescriptorsFunction& describe_frame, const ReferenceViewsOptions& options) {
  if (options.max_views < 1 || options.max_candidates < 1) {
    return absl::InvalidArgumentError(
        absl::StrFormat("max_views %d and max_candidates %d must be >= 1", options.max_views,
                        options.max_candidates));
  }
  const geometry::PinholeCamera& camera = log.camera();
  if (pixel.x < 0 || pixel.y < 0 || pixel.x >= camera.width() || pixel.y >= camera.height()) {
    return absl::InvalidArgumentError(
        absl::StrFormat("pixel (%d, %d) outside the %dx%d reference image", pixel.x, pixel.y,
                        camera.width(), camera.height()));
  }
  DON_RETURN_IF_ERROR(log.Frame(frame).status());
  const auto single = [&](std::string reason) -> absl::StatusOr<MultiViewReference> {
    MultiViewReference result;
    DON_ASSIGN_OR_RETURN(const ScaledDescriptors described, describe_frame(frame));
    const double s = described.scale;
    DON_ASSIGN_OR_RETURN(result.descriptor,
                         DescriptorAtSubpixel(described.descriptors, (pixel.x + 0.5) * s - 0.5,
                                              (pixel.y + 0.5) * s - 0.5));
    result.used.push_back({frame, Eigen::Vector2d(pixel.x, pixel.y)});
    result.visible = 1;
    result.single_view_reason = std::move(reason);
    return result;
  };
  if (options.max_views == 1) return single("one view asked for");
  if (!log.HasRenderedDepth(frame)) {
    return single("the scene has no depth rendered from a reconstruction (not processed)");
  }
  // Candidates: the clicked frame first, then frames with images and rendered depth, evenly
  // spaced over the scan.
  std::vector<int> usable;
  for (int index : log.FrameIndices()) {
    if (index != frame && log.HasImages(index) && log.HasRenderedDepth(index)) {
      usable.push_back(index);
    }
  }
  std::vector<int> frames{frame};
  const size_t count = std::min<size_t>(usable.size(), options.max_candidates);
  if (count > 0) {
    for (size_t pick : Spread(usable.size(), count)) frames.push_back(usable[pick]);
  }
  std::vector<ReferenceView> views;
  for (int index : frames) {
    DON_ASSIGN_OR_RETURN(cv::Mat depth, log.ReadRenderedDepthMm(index));
    DON_ASSIGN_OR_RETURN(geometry::RigidTransform X_WC, log.X_WC(index));
    views.push_back({camera, X_WC, std::move(depth)});
  }
  absl::StatusOr<MultiViewReference> result = MultiViewReferenceDescriptor(
      views, [&](int view) { return describe_frame(frames[view]); }, 0, pixel, options);
  if (absl::IsFailedPrecondition(result.status())) {
    return single(std::string(result.status().message()));
  }
  if (!result.ok()) return result.status();
  for (ReferenceProjection& used : result->used) used.view = frames[used.view];
  return result;
}

FrameDescriptorsFunction DescribeSceneFrames(const scene::SceneLog& log,
                                             const DescribeFunction& describe, int model_width) {
  return [&log, describe, model_width](int frame) -> absl::StatusOr<ScaledDescriptors> {
    DON_ASSIGN_OR_RETURN(const cv::Mat rgb, log.ReadRgb(frame));
    return DescribeAtModelWidth(describe, rgb, model_width);
  };
}

}  // namespace don::model
