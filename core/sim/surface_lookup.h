#pragma once
// Where a rest-surface point of an object shows in a render (simulator ground truth, for
// evaluation and tests only): the pixel of that object whose undeformed surface point
// (RenderOutput::surface_O) is nearest a given point in O.
// Thread-safe: a pure function.

#include <optional>

#include "Eigen/Core"
#include "core/sim/renderer.h"
#include "opencv2/core.hpp"

namespace don::sim {

struct SurfacePixel {
  Eigen::Vector2d uv = Eigen::Vector2d::Zero();  ///< pixel (u right, v down)
  double distance_m = 0;  ///< from its surface point to the given point, in O
};

/// The pixel showing `instance_id` whose surface_O is nearest p_O, among the pixels where `mask`
/// (CV_8UC1, the render's size) is nonzero; an empty mask means every pixel. Nothing when no
/// such pixel shows the object.
std::optional<SurfacePixel> NearestSurfacePixel(const RenderOutput& truth, int instance_id,
                                                const Eigen::Vector3d& p_O,
                                                const cv::Mat& mask = cv::Mat());

}  // namespace don::sim
