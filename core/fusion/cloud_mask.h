#pragma once
// Object masks from a reconstruction that is a point cloud, not a mesh: the DON dataset's logs
// ship `fusion_pointcloud.ply` (no triangles to render), so a frame's mask comes from its depth
// image instead. Each pixel with depth is back-projected into W and takes the label of the
// nearest reconstruction point, if one lies within `max_distance_m`; else 0.
//
// Use it with the log's depth rendered from the reconstruction (rendered_images/, which the
// original pipeline made with the undistorted pinhole model: pass a camera without distortion)
// or with raw sensor depth. Frames and units: W, metres; depth CV_16UC1 millimetres, 0 = none.
// Thread safety: a pure function (PCL's KD-tree stays in the .cc).

#include <vector>

#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "core/geometry/camera.h"
#include "core/geometry/rigid_transform.h"
#include "opencv2/core.hpp"

namespace don::fusion {

/// CV_8UC1 image of labels (0..255) of `camera`'s size. INVALID_ARGUMENT when the sizes of
/// `points_W` and `labels` differ, the cloud is empty, a label is outside 0..255, or the depth
/// image is not CV_16UC1 of the camera's size.
absl::StatusOr<cv::Mat> LabelDepthImage(const std::vector<Eigen::Vector3f>& points_W,
                                        const std::vector<int>& labels, const cv::Mat& depth_mm,
                                        const geometry::PinholeCamera& camera,
                                        const geometry::RigidTransform& X_WC,
                                        double max_distance_m = 0.005);

}  // namespace don::fusion
