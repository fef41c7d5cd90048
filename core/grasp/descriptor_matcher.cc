#include "core/grasp/descriptor_matcher.h"

#include <chrono>
#include <utility>

#include "core/common/status_macros.h"
#include "core/model/best_match.h"

namespace don::grasp {

Matcher MakeDescriptorMatcher(model::DescribeFunction describe, int image_width,
                              std::vector<float> reference) {
  return [describe = std::move(describe), image_width, reference = std::move(reference)](
             const cv::Mat& rgb, const cv::Mat& search_mask) -> absl::StatusOr<PixelMatch> {
    const auto inference_start = std::chrono::steady_clock::now();
    DON_ASSIGN_OR_RETURN(const model::ScaledDescriptors described,
                         model::DescribeAtModelWidth(describe, rgb, image_width));
    const double inference_s =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - inference_start).count();
    DON_ASSIGN_OR_RETURN(
        const model::SubpixelMatch best,
        model::FindSubpixelMatch(described.descriptors, reference, described.scale, search_mask));
    PixelMatch match;
    match.inference_s = inference_s;
    match.uv = Eigen::Vector2d(best.uv.x, best.uv.y);
    match.distance = best.distance;
    match.cost_map = best.distance_map;  // for multi-view voting
    match.cost_map_scale = described.scale;
    return match;
  };
}

}  // namespace don::grasp
