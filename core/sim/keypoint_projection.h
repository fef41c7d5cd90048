#pragma once
// Ground-truth keypoints per recorded frame: where each named keypoint (core/sim/keypoints.h) of
// each object of a scene is in the image, and whether the camera sees it.
//
// What a recorded scene already stores is enough, so scenes collected before keypoints existed
// work too: ground_truth/world.yaml holds every object's name, pose X_WO and deformation; the
// keypoint's rest point p_O comes from the object library; the frame's camera pose X_WC and
// intrinsics come from processed/images/ (pose_data.yaml, camera_info.yaml); the visibility test
// reads the frame's noiseless depth and instance ids from ground_truth/.
//
//   p_W  = X_WO * Deform(p_O)          (the renderer's own map of rest vertices to W)
//   p_C  = X_WC^-1 * p_W,  (u, v) = Project(p_C)
//   in view:  z_C > 0 and (u, v) inside the image;
//   visible:  in view, and within `window_radius_px` of (u, v) some pixel shows the same object
//             (instance id) with true depth within `depth_tolerance_m` of z_C; a keypoint behind
//             another object, behind its own object's other side, or outside the image is not.
//
// The recorded X_WC is the robot's reported camera pose. In the simulator it is the true pose
// unless the camera is mounted off its nominal extrinsics (a server-only option), in which case
// the depth test fails and keypoints read as not visible rather than at a wrong pixel.
// Thread-compatible value types; SceneKeypoints is immutable after Open().

#include <cmath>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "core/geometry/camera.h"
#include "core/geometry/rigid_transform.h"
#include "core/scene/scene_log.h"
#include "core/sim/deformation.h"
#include "core/sim/ground_truth.h"
#include "core/sim/keypoints.h"
#include "core/sim/object_library.h"
#include "opencv2/core.hpp"

namespace don::sim {

/// One keypoint of one placed object, in W.
struct PosedKeypoint {
  int instance_id = 0;
  std::string object;    ///< library name, e.g. "sneakers"
  std::string category;  ///< e.g. "shoe"
  std::string name;      ///< keypoint name, e.g. "heel"
  Eigen::Vector3f p_O = Eigen::Vector3f::Zero();  ///< rest point in O
  Eigen::Vector3d p_W = Eigen::Vector3d::Zero();  ///< posed and deformed, metres
};

/// The keypoints of `model` placed at X_WO with `deformation`: p_W = X_WO * Deform(p_O).
std::vector<PosedKeypoint> PoseKeypoints(const ObjectModel& model,
                                         const std::vector<ObjectKeypoint>& keypoints,
                                         const geometry::RigidTransform& X_WO,
                                         const Deformation& deformation, int instance_id);

struct KeypointVisibilityOptions {
  double depth_tolerance_m = 0.01;
  int window_radius_px = 1;
};

/// One keypoint in one frame.
struct KeypointObservation {
  PosedKeypoint keypoint;
  Eigen::Vector2d uv = Eigen::Vector2d::Constant(NAN);  ///< full-resolution pixel
  double depth_m = NAN;                                  ///< z in C
  bool in_view = false;
  bool visible = false;
  /// When visible: the image pixel within the window that passed the test (the one nearest
  /// uv), a pixel that shows the object; (-1, -1) otherwise.
  cv::Point pixel = cv::Point(-1, -1);
};

/// Projects keypoints into a frame and tests visibility against the frame's true depth and
/// instance ids (CV_32FC1 metres and CV_16UC1, the camera's size; see ground_truth.h).
std::vector<KeypointObservation> ProjectKeypoints(const std::vector<PosedKeypoint>& keypoints,
                                                  const geometry::PinholeCamera& camera,
                                                  const geometry::RigidTransform& X_WC,
                                                  const cv::Mat& instance, const cv::Mat& depth_m,
                                                  const KeypointVisibilityOptions& options = {});

/// A recorded scene's keypoints: world.yaml's objects with keypoint definitions, posed.
class SceneKeypoints {
 public:
  /// Reads `scene_dir`'s camera, poses and ground_truth/world.yaml and computes the keypoints
  /// of every object that has definitions (objects without them are skipped). FAILED_PRECONDITION
  /// when the scene has no world.yaml (not collected by the simulator).
  static absl::StatusOr<SceneKeypoints> Open(const std::filesystem::path& scene_dir,
                                             const ObjectLibrary& library);

  const std::vector<WorldObjectRecord>& objects() const { return objects_; }
  const std::vector<PosedKeypoint>& keypoints() const { return keypoints_; }
  const geometry::PinholeCamera& camera() const { return camera_; }

  /// The frame's observations (reads its ground truth). NOT_FOUND for a frame without a pose.
  absl::StatusOr<std::vector<KeypointObservation>> Observe(
      int frame_index, const KeypointVisibilityOptions& options = {}) const;
  /// The same from an already read ground-truth frame.
  absl::StatusOr<std::vector<KeypointObservation>> Observe(
      int frame_index, const GroundTruthFrame& truth,
      const KeypointVisibilityOptions& options = {}) const;

 private:
  SceneKeypoints(scene::SceneLog log, geometry::PinholeCamera camera)
      : log_(std::move(log)), camera_(std::move(camera)) {}
  scene::SceneLog log_;
  geometry::PinholeCamera camera_;
  std::map<int, geometry::RigidTransform> X_WC_;  // by frame index
  std::vector<WorldObjectRecord> objects_;
  std::vector<PosedKeypoint> keypoints_;
};

}  // namespace don::sim
