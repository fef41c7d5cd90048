#include "core/sim/keypoint_sheet.h"

#include <cmath>

#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"
#include "core/sim/keypoint_projection.h"
#include "core/sim/world.h"
#include "opencv2/imgproc.hpp"

namespace don::sim {
namespace {

cv::Point ToPoint(const Eigen::Vector2d& uv) {
  return cv::Point(static_cast<int>(std::lround(uv.x())), static_cast<int>(std::lround(uv.y())));
}

}  // namespace

absl::StatusOr<cv::Mat> DrawKeypointSheet(std::shared_ptr<const ObjectModel> model,
                                          const std::vector<ObjectKeypoint>& keypoints,
                                          const Deformation& deformation) {
  DON_CHECK(model != nullptr);
  DON_ASSIGN_OR_RETURN(std::unique_ptr<SimWorld> world, SimWorld::Create());
  const geometry::PinholeCamera camera = geometry::PinholeCamera::Carmine();
  geometry::RigidTransform X_WO = geometry::RigidTransform::Identity();
  X_WO.translation() = world->workspace_centre_W();
  DON_ASSIGN_OR_RETURN(const int id, world->AddObject(model, X_WO, deformation));
  world->set_lighting(Lighting{});
  DON_RETURN_IF_ERROR(world->Commit());
  const std::vector<PosedKeypoint> posed =
      PoseKeypoints(*model, keypoints, X_WO, deformation, id);
  const Eigen::AlignedBox3f box = model->mesh.Bounds();
  const Eigen::Vector3d centre =
      X_WO * Eigen::Vector3d(0, 0, 0.5 * static_cast<double>(box.sizes().z()));
  const double distance = 0.3 + 1.3 * static_cast<double>(box.sizes().maxCoeff());
  struct View {
    const char* caption;
    Eigen::Vector3d direction_to_eye;
    Eigen::Vector3d up;
  };
  const std::vector<View> views = {
      {"top (+y up)", {0, -0.02, 1}, {0, 1, 0}},
      {"from -y", {0, -1, 0.5}, {0, 0, 1}},
      {"from +x", {1, 0, 0.5}, {0, 0, 1}},
      {"from +y", {0, 1, 0.5}, {0, 0, 1}},
  };
  std::vector<cv::Mat> panels;
  for (const View& view : views) {
    const Eigen::Vector3d eye = centre + distance * view.direction_to_eye.normalized();
    const geometry::RigidTransform X_WC = geometry::LookAt(eye, centre, view.up);
    DON_ASSIGN_OR_RETURN(RenderOutput render, world->Render(camera, X_WC));
    cv::Mat bgr;
    cv::cvtColor(render.rgb, bgr, cv::COLOR_RGB2BGR);
    const geometry::RigidTransform X_CW = X_WC.inverse();
    const Eigen::Vector2d origin = camera.Project(X_CW * X_WO.translation());
    const cv::Scalar axis_colours[3] = {{0, 0, 255}, {0, 200, 0}, {255, 0, 0}};  // BGR
    for (int axis = 0; axis < 3; ++axis) {
      const Eigen::Vector3d tip = X_WO * (0.1 * Eigen::Vector3d::Unit(axis));
      cv::arrowedLine(bgr, ToPoint(origin), ToPoint(camera.Project(X_CW * tip)),
                      axis_colours[axis], 2, cv::LINE_AA, 0, 0.15);
    }
    for (const auto& o : ProjectKeypoints(posed, camera, X_WC, render.instance, render.depth_m)) {
      if (!o.in_view) continue;
      const cv::Point p = ToPoint(o.uv);
      if (o.visible) {
        cv::circle(bgr, p, 7, cv::Scalar(0, 255, 0), cv::FILLED, cv::LINE_AA);
        cv::circle(bgr, p, 7, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
      } else {
        cv::circle(bgr, p, 7, cv::Scalar(0, 0, 255), 2, cv::LINE_AA);
      }
      for (const auto& [colour, thickness] :
           {std::pair{cv::Scalar(255, 255, 255), 4}, std::pair{cv::Scalar(0, 0, 0), 2}}) {
        cv::putText(bgr, o.keypoint.name, p + cv::Point(10, -8), cv::FONT_HERSHEY_SIMPLEX, 0.8,
                    colour, thickness, cv::LINE_AA);
      }
    }
    cv::putText(bgr, absl::StrCat(model->name, ": ", view.caption), cv::Point(10, 32),
                cv::FONT_HERSHEY_SIMPLEX, 1.0, cv::Scalar(255, 255, 255), 2, cv::LINE_AA);
    cv::Mat half;
    cv::resize(bgr, half, cv::Size(), 0.5, 0.5, cv::INTER_AREA);
    panels.push_back(half);
  }
  cv::Mat top, bottom, sheet, sheet_rgb;
  cv::hconcat(std::vector<cv::Mat>{panels[0], panels[1]}, top);
  cv::hconcat(std::vector<cv::Mat>{panels[2], panels[3]}, bottom);
  cv::vconcat(top, bottom, sheet);
  cv::cvtColor(sheet, sheet_rgb, cv::COLOR_BGR2RGB);
  return sheet_rgb;
}

}  // namespace don::sim
