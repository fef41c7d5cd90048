#pragma once
// The production Matcher (grasp_pipeline.h): a descriptor model's best match of one reference
// descriptor, sub-pixel, in full-resolution pixels. Each image is described at the model's
// training width (model::DescribeAtModelWidth), the best match searched among the masked
// descriptor pixels and refined by a parabola (model::FindSubpixelMatch); the distance map
// goes with it for multi-view voting. The network's forward pass is timed as inference.
//
// One adapter for every front end (`don grasp`, GraspingService), which may wrap it (to keep
// the images, to draw the match). Thread-safe when `describe` is.

#include <vector>

#include "core/grasp/grasp_pipeline.h"
#include "core/model/model_resolution.h"

namespace don::grasp {

/// `reference`: the descriptor to find (size D, model::ReferenceDescriptorAt); `image_width`:
/// the model's training width (model::ModelFolder::image_width; <= 0: describe at the image's
/// own size).
Matcher MakeDescriptorMatcher(model::DescribeFunction describe, int image_width,
                              std::vector<float> reference);

}  // namespace don::grasp
