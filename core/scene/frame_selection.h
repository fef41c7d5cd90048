#pragma once
// Keyframe selection by camera motion (paper appendix A: keep a frame when the camera moved
// enough since the last kept frame).

#include <vector>

#include "core/geometry/rigid_transform.h"

namespace don::scene {

struct FrameSelectionOptions {
  double min_translation_m = 0.05;    ///< keep once the camera moved at least this far ...
  double min_rotation_rad = 0.174533;  ///< ... or rotated at least this much (10 degrees)
};

/// Returns the positions (into `X_WC`) of the frames to keep. The first frame is always kept;
/// a later frame is kept once its translation or rotation from the last *kept* frame reaches
/// either threshold.
std::vector<int> SelectFramesByMotion(const std::vector<geometry::RigidTransform>& X_WC,
                                      const FrameSelectionOptions& options = {});

}  // namespace don::scene
