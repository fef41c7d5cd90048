#pragma once
// A reference descriptor averaged over the views of the reference scene that see the clicked
// point (self-supervised: the scene's depth and camera poses, what training uses too).
//
// Why: a reference taken from one image carries that image's descriptor error, and every later
// match inherits it the same way. In the demo the views of a new scene agreed with each other
// within 1.5 mm on a point 11.5 mm beside the click, the signature of an error in the reference
// rather than in the views. The descriptor of one physical point, averaged over several views of
// it, is a steadier estimate of what the network says about that point.
//
// Method: the clicked pixel u of view c is lifted with c's depth at round(u),
//   p_W = X_WC_c * BackProject(u, z_c(u)),
// and projected into every other view k: u_k = Project(X_WC_k^-1 * p_W). View k sees the point
// when u_k lies at least border_px inside its image, the point is in front of it, and k's depth
// at round(u_k) is within occlusion_tolerance_m of the projected depth (nearer means something
// occludes the point; farther, a depth edge). Of the views that see it, up to max_views (the
// clicked one always among them) are taken evenly spaced in their given order (a scan's frames
// are in trajectory order, so they spread over the viewpoints). Each is described at the model's
// width (model::DescribeAtModelWidth) and its descriptor interpolated at u_k; the reference is
// the plain mean. Optionally (max_distance_to_clicked > 0; off in SetReference, don grasp and
// don evaluate) a view whose descriptor at u_k is farther than that from the clicked view's is
// left out as seeing something else. Off, since measured no better: at the model's calibrated
// threshold the toy train's cross-scene median was 2.81 px against 2.78 without it, at 1.5x the
// same (docs/results.md, "Multi-view references").
// A click behind a depth edge (some depth within edge_radius_px of the pixel nearer than the
// pixel's own by more than max_edge_jump_m) is not lifted: the pixel's depth is the background
// behind a silhouette (a keypoint on a shoe's collar rim would be lifted onto the table), and
// the clicked view alone is used (FAILED_PRECONDITION, see below). On the edge's near side the
// pixel's depth is the surface clicked, and it is lifted.
// Frames: W the scene's world, C the view's camera (OpenCV convention). Metres, pixels of the
// full-resolution images. Thread-safe when `describe_view` is.

#include <functional>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "core/geometry/camera.h"
#include "core/geometry/rigid_transform.h"
#include "core/model/model_resolution.h"
#include "core/scene/scene_log.h"
#include "opencv2/core.hpp"

namespace don::model {

/// What the averaging needs of one view besides its RGB image.
struct ReferenceView {
  geometry::PinholeCamera camera = geometry::PinholeCamera::Carmine();
  geometry::RigidTransform X_WC = geometry::RigidTransform::Identity();
  /// CV_16UC1 depth in mm (the depth rendered from the reconstruction where there is one), the
  /// camera's size; 0 = no depth.
  cv::Mat depth_mm;
};

struct ReferenceViewsOptions {
  /// The most views averaged, the clicked one included (>= 1; 1: the clicked view alone).
  int max_views = 8;
  double occlusion_tolerance_m = 0.003;
  /// Projections nearer the border than this are not used (descriptors there see half a patch).
  int border_px = 8;
  /// A click behind a depth edge (see the header comment): the window's radius and the jump.
  int edge_radius_px = 2;
  double max_edge_jump_m = 0.050;
  /// Views whose descriptor is farther than this from the clicked view's are not averaged;
  /// 0: every view that sees the point is.
  double max_distance_to_clicked = 0;
  /// SceneReferenceDescriptor: the scene frames considered, evenly spaced over the scan (their
  /// depth images are read to check visibility).
  int max_candidates = 48;
};

/// The clicked point's projection into one view that sees it.
struct ReferenceProjection {
  int view = 0;            ///< index into the views
  Eigen::Vector2d uv;      ///< full-resolution pixel
  /// MultiViewReferenceDescriptor: the L2 distance of this view's descriptor at uv from the
  /// clicked view's (0 for the clicked view).
  double distance_to_clicked = 0;
};

struct MultiViewReference {
  std::vector<float> descriptor;  ///< the mean descriptor, size D
  Eigen::Vector3d p_W = Eigen::Vector3d::Zero();  ///< the clicked point lifted by its depth
  /// The views averaged, the clicked view first.
  std::vector<ReferenceProjection> used;
  /// Views that saw the point but disagreed with the clicked view (max_distance_to_clicked).
  std::vector<ReferenceProjection> disagreed;
  int visible = 0;  ///< views that see the point (>= used.size() + disagreed.size())
  /// SceneReferenceDescriptor: why the clicked frame alone was used (empty when averaged).
  std::string single_view_reason;
};

/// The views (other than `clicked`) that see p_W, in order, with its projection; see the header
/// comment. INVALID_ARGUMENT for a view whose depth image is not CV_16UC1 of its camera's size.
absl::StatusOr<std::vector<ReferenceProjection>> ProjectIntoViews(
    const std::vector<ReferenceView>& views, int clicked, const Eigen::Vector3d& p_W,
    const ReferenceViewsOptions& options);

/// View k's descriptor image at the model's width (DescribeAtModelWidth of its RGB image).
using ViewDescriptorsFunction = std::function<absl::StatusOr<ScaledDescriptors>(int view)>;

/// The reference descriptor of full-resolution pixel `pixel` of view `clicked`, averaged over up
/// to options.max_views views (see the header comment); `describe_view` gives their descriptor
/// images. INVALID_ARGUMENT for a clicked index or pixel outside range, max_views < 1, or bad
/// images; FAILED_PRECONDITION when the clicked view has no depth at the pixel or the pixel is
/// behind a depth edge (the caller may then fall back to model::ReferenceDescriptorAt). `describe_view`'s errors as they are.
absl::StatusOr<MultiViewReference> MultiViewReferenceDescriptor(
    const std::vector<ReferenceView>& views, const ViewDescriptorsFunction& describe_view,
    int clicked, cv::Point pixel, const ReferenceViewsOptions& options);

/// A scene frame's descriptor image at the model's width.
using FrameDescriptorsFunction = std::function<absl::StatusOr<ScaledDescriptors>(int frame)>;

/// The reference descriptor of full-resolution pixel `pixel` of frame `frame` of a scene: averaged
/// (MultiViewReferenceDescriptor) over its frames with images and depth rendered from the
/// reconstruction (a processed scene), up to options.max_candidates of them considered; used[].view
/// are then frame indices. Where the scene has no rendered depth for the frame or none at the
/// pixel, the frame's own descriptor (used = {frame}, single_view_reason says why).
/// INVALID_ARGUMENT for a pixel outside the image or bad options; NOT_FOUND for an unknown
/// frame; the log's and `describe_frame`'s errors as they are.
absl::StatusOr<MultiViewReference> SceneReferenceDescriptor(
    const scene::SceneLog& log, int frame, cv::Point pixel,
    const FrameDescriptorsFunction& describe_frame, const ReferenceViewsOptions& options);

/// describe_frame for SceneReferenceDescriptor: reads the frame's RGB image and describes it at
/// `model_width` (DescribeAtModelWidth).
FrameDescriptorsFunction DescribeSceneFrames(const scene::SceneLog& log,
                                             const DescribeFunction& describe, int model_width);

}  // namespace don::model
