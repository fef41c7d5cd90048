#include "core/sim/contact_sheet.h"

#include <algorithm>
#include <vector>

#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"
#include "core/sim/ground_truth.h"
#include "opencv2/imgproc.hpp"

namespace don::sim {

absl::Status WriteContactSheet(const scene::SceneLog& log, const std::filesystem::path& path) {
  const std::vector<int> indices = log.FrameIndices();
  if (indices.empty()) return absl::FailedPreconditionError("scene has no frames");
  const int rows = std::min<int>(4, indices.size());
  const int tile_w = 320, tile_h = 240;
  cv::Mat sheet(rows * tile_h, 3 * tile_w, CV_8UC3, cv::Scalar(0, 0, 0));
  for (int r = 0; r < rows; ++r) {
    const int index = indices[(indices.size() - 1) * r / std::max(1, rows - 1)];
    DON_ASSIGN_OR_RETURN(cv::Mat rgb, log.ReadRgb(index));
    DON_ASSIGN_OR_RETURN(cv::Mat depth, log.ReadDepthMm(index));
    DON_ASSIGN_OR_RETURN(GroundTruthFrame truth,
                         ReadGroundTruthFrame(log.ground_truth_dir(), index));
    cv::Mat tile;
    cv::resize(rgb, tile, cv::Size(tile_w, tile_h), 0, 0, cv::INTER_AREA);
    tile.copyTo(sheet(cv::Rect(0, r * tile_h, tile_w, tile_h)));
    // Depth: 0.3 m .. 1.2 m mapped onto a colour map; invalid pixels black.
    cv::Mat depth8, coloured;
    depth.convertTo(depth8, CV_8U, 255.0 / 900.0, -300.0 * 255.0 / 900.0);
    cv::applyColorMap(depth8, coloured, cv::COLORMAP_TURBO);
    cv::cvtColor(coloured, coloured, cv::COLOR_BGR2RGB);
    coloured.setTo(cv::Scalar(0, 0, 0), depth == 0);
    cv::resize(coloured, tile, cv::Size(tile_w, tile_h), 0, 0, cv::INTER_NEAREST);
    tile.copyTo(sheet(cv::Rect(tile_w, r * tile_h, tile_w, tile_h)));
    cv::Mat overlay = rgb.clone();
    overlay.setTo(cv::Scalar(255, 40, 40), truth.instance > 0);
    cv::addWeighted(rgb, 0.45, overlay, 0.55, 0, overlay);
    cv::resize(overlay, tile, cv::Size(tile_w, tile_h), 0, 0, cv::INTER_AREA);
    tile.copyTo(sheet(cv::Rect(2 * tile_w, r * tile_h, tile_w, tile_h)));
    cv::putText(sheet, absl::StrCat("frame ", index), cv::Point(6, r * tile_h + 18),
                cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
  }
  cv::putText(sheet, "rgb", cv::Point(tile_w - 40, 18), cv::FONT_HERSHEY_SIMPLEX, 0.5,
              cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
  cv::putText(sheet, "depth (raw sensor)", cv::Point(2 * tile_w - 160, 18),
              cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
  cv::putText(sheet, "object mask (sim ground truth)", cv::Point(3 * tile_w - 260, 18),
              cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
  return scene::WriteImage(path, sheet);
}

}  // namespace don::sim
