#include "core/sim/surface_lookup.h"

#include <cstdint>
#include <limits>

namespace don::sim {

std::optional<SurfacePixel> NearestSurfacePixel(const RenderOutput& truth, int instance_id,
                                                const Eigen::Vector3d& p_O, const cv::Mat& mask) {
  std::optional<SurfacePixel> best;
  double nearest = std::numeric_limits<double>::infinity();
  for (int v = 0; v < truth.instance.rows; ++v) {
    for (int u = 0; u < truth.instance.cols; ++u) {
      if (truth.instance.at<uint16_t>(v, u) != instance_id) continue;
      if (!mask.empty() && mask.at<uint8_t>(v, u) == 0) continue;
      const cv::Vec3f s = truth.surface_O.at<cv::Vec3f>(v, u);
      const double d = (Eigen::Vector3d(s[0], s[1], s[2]) - p_O).norm();
      if (d < nearest) {
        nearest = d;
        best = SurfacePixel{Eigen::Vector2d(u, v), d};
      }
    }
  }
  return best;
}

}  // namespace don::sim
