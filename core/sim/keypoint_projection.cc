#include "core/sim/keypoint_projection.h"

#include <cmath>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/common/status_macros.h"

namespace don::sim {
namespace fs = std::filesystem;

std::vector<PosedKeypoint> PoseKeypoints(const ObjectModel& model,
                                         const std::vector<ObjectKeypoint>& keypoints,
                                         const geometry::RigidTransform& X_WO,
                                         const Deformation& deformation, int instance_id) {
  std::vector<Eigen::Vector3f> rest;
  for (const auto& keypoint : keypoints) rest.push_back(keypoint.p_O);
  // The same map the renderer's vertices go through (SimWorld::ObjectVertices_W): the
  // deformation depends on the REST model's bounds, not on the keypoints'.
  const std::vector<Eigen::Vector3f> deformed = Deform(rest, model.mesh.Bounds(), deformation);
  std::vector<PosedKeypoint> posed;
  for (size_t k = 0; k < keypoints.size(); ++k) {
    PosedKeypoint p;
    p.instance_id = instance_id;
    p.object = model.name;
    p.category = model.category;
    p.name = keypoints[k].name;
    p.p_O = keypoints[k].p_O;
    p.p_W = X_WO * deformed[k].cast<double>();
    posed.push_back(std::move(p));
  }
  return posed;
}

std::vector<KeypointObservation> ProjectKeypoints(const std::vector<PosedKeypoint>& keypoints,
                                                  const geometry::PinholeCamera& camera,
                                                  const geometry::RigidTransform& X_WC,
                                                  const cv::Mat& instance, const cv::Mat& depth_m,
                                                  const KeypointVisibilityOptions& options) {
  DON_CHECK(instance.type() == CV_16UC1 && depth_m.type() == CV_32FC1 &&
            instance.size() == depth_m.size());
  const geometry::RigidTransform X_CW = X_WC.inverse();
  std::vector<KeypointObservation> observations;
  for (const PosedKeypoint& keypoint : keypoints) {
    KeypointObservation o;
    o.keypoint = keypoint;
    const Eigen::Vector3d p_C = X_CW * keypoint.p_W;
    o.depth_m = p_C.z();
    if (p_C.z() > 1e-6) {
      o.uv = camera.Project(p_C);
      o.in_view = camera.Contains(o.uv) && o.uv.x() < instance.cols - 0.5 &&
                  o.uv.y() < instance.rows - 0.5;
    }
    if (o.in_view) {
      const int u0 = static_cast<int>(std::lround(o.uv.x()));
      const int v0 = static_cast<int>(std::lround(o.uv.y()));
      const int r = options.window_radius_px;
      double best = 1e18;
      for (int v = std::max(0, v0 - r); v <= std::min(instance.rows - 1, v0 + r); ++v) {
        for (int u = std::max(0, u0 - r); u <= std::min(instance.cols - 1, u0 + r); ++u) {
          if (instance.at<uint16_t>(v, u) != keypoint.instance_id) continue;
          if (std::abs(depth_m.at<float>(v, u) - p_C.z()) > options.depth_tolerance_m) continue;
          const double d = (Eigen::Vector2d(u, v) - o.uv).squaredNorm();
          if (d < best) {
            best = d;
            o.visible = true;
            o.pixel = cv::Point(u, v);
          }
        }
      }
    }
    observations.push_back(std::move(o));
  }
  return observations;
}

absl::StatusOr<SceneKeypoints> SceneKeypoints::Open(const fs::path& scene_dir,
                                                    const ObjectLibrary& library) {
  DON_ASSIGN_OR_RETURN(scene::SceneLog log, scene::SceneLog::Open(scene_dir));
  const fs::path world = log.ground_truth_dir() / "world.yaml";
  if (!fs::exists(world)) {
    return absl::FailedPreconditionError(absl::StrCat(
        "scene ", scene_dir.string(),
        " has no ground_truth/world.yaml: keypoints need a scene collected by the simulator"));
  }
  geometry::PinholeCamera camera = log.camera();
  SceneKeypoints scene(std::move(log), std::move(camera));
  for (const auto& frame : scene.log_.frames()) scene.X_WC_[frame.index] = frame.X_WC;
  DON_ASSIGN_OR_RETURN(scene.objects_, ReadWorldObjects(world));
  for (const WorldObjectRecord& object : scene.objects_) {
    if (!HasKeypoints(object.name)) continue;
    DON_ASSIGN_OR_RETURN(auto model, library.Load(object.name));
    DON_ASSIGN_OR_RETURN(std::vector<ObjectKeypoint> keypoints, ComputeKeypoints(*model));
    for (auto& posed :
         PoseKeypoints(*model, keypoints, object.X_WO, object.deformation, object.instance_id)) {
      scene.keypoints_.push_back(std::move(posed));
    }
  }
  return scene;
}

absl::StatusOr<std::vector<KeypointObservation>> SceneKeypoints::Observe(
    int frame_index, const KeypointVisibilityOptions& options) const {
  DON_ASSIGN_OR_RETURN(GroundTruthFrame truth,
                       ReadGroundTruthFrame(log_.ground_truth_dir(), frame_index));
  return Observe(frame_index, truth, options);
}

absl::StatusOr<std::vector<KeypointObservation>> SceneKeypoints::Observe(
    int frame_index, const GroundTruthFrame& truth,
    const KeypointVisibilityOptions& options) const {
  const auto pose = X_WC_.find(frame_index);
  if (pose == X_WC_.end()) {
    return absl::NotFoundError(absl::StrFormat("scene %s has no pose for frame %d",
                                               log_.scene_dir().string(), frame_index));
  }
  if (truth.instance.cols != camera_.width() || truth.instance.rows != camera_.height()) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "ground truth of frame %d is %dx%d, the camera %dx%d", frame_index, truth.instance.cols,
        truth.instance.rows, camera_.width(), camera_.height()));
  }
  return ProjectKeypoints(keypoints_, camera_, pose->second, truth.instance, truth.depth_m,
                          options);
}

}  // namespace don::sim
