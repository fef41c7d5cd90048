#pragma once
// A picture of an object's keypoints, for checking their definitions by eye: the object alone
// at the workspace centre (yaw 0, optionally deformed), rendered from above (+y of O up in the
// image) and from -y, +x and +y, with each keypoint's ground-truth projection (filled green:
// visible; red ring: hidden) and name, and the object frame's axes (x red, y green, z blue,
// 10 cm). Four 320x240 tiles in a 2x2 sheet, RGB channel order. Thread-safe.

#include <vector>

#include "absl/status/statusor.h"
#include "core/sim/deformation.h"
#include "core/sim/keypoints.h"
#include "core/sim/mesh.h"
#include "opencv2/core.hpp"

namespace don::sim {

absl::StatusOr<cv::Mat> DrawKeypointSheet(std::shared_ptr<const ObjectModel> model,
                                          const std::vector<ObjectKeypoint>& keypoints,
                                          const Deformation& deformation = {});

}  // namespace don::sim
