#pragma once
// The robot the server owns: an arm with a wrist-mounted RGBD camera and a parallel-jaw gripper.
//
// Frames: W robot base (z up, metres), E end effector (flange), C camera (OpenCV: x right,
// y down, z forward), G gripper (origin between the fingertips; z = approach direction, y = the
// direction the fingers close along). The camera is mounted on the wrist: X_WC = X_WE * X_EC.
//
// E-stop: EStop() latches; every motion, capture or gripper call then fails with
// FAILED_PRECONDITION until Reset(). Implementations must be thread-safe (one caller at a time
// owns the robot at the server level, but EStop may arrive concurrently from any thread).

#include <algorithm>
#include <cstdint>
#include <string>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/geometry/camera.h"
#include "core/geometry/rigid_transform.h"
#include "opencv2/core.hpp"

namespace don::robot {

struct RobotStatus {
  std::string backend;    ///< e.g. "sim"
  bool estopped = false;  ///< latched until Reset()
  bool gripper_closed = false;
  geometry::RigidTransform X_WE = geometry::RigidTransform::Identity();
  geometry::RigidTransform X_EC = geometry::RigidTransform::Identity();  ///< hand-eye extrinsics in use
};

/// One RGBD capture with the pose the robot reports for it.
struct RgbdFrame {
  cv::Mat rgb;       ///< CV_8UC3, RGB order
  cv::Mat depth_mm;  ///< CV_16UC1, millimetres, 0 = invalid (raw sensor depth)
  geometry::RigidTransform X_WC = geometry::RigidTransform::Identity();
  int64_t timestamp_ns = 0;
};

/// What a grasp did.
struct GraspOutcome {
  bool contact = false;  ///< both fingers touched a surface of the same object
  bool held = false;     ///< antipodal contact within the opening: the object was lifted
  int object_instance_id = 0;  ///< 0 when nothing was grasped
  std::string object_name;
  /// Midpoint of the two finger contacts, in W, and (in simulation) the corresponding point on
  /// the undeformed object surface, in the object's frame O.
  Eigen::Vector3d contact_midpoint_W = Eigen::Vector3d::Zero();
  Eigen::Vector3d contact_midpoint_O = Eigen::Vector3d::Zero();
  double width_m = 0;  ///< finger separation at closure
  std::string detail;  ///< why it failed, if it did
};

/// How far p_W is from the point a grasp closed on: its distance to the closing segment between
/// the two finger contacts (contact_midpoint_W +- width_m / 2 along y_G, the closing axis of the
/// executed pose). The segment, not the midpoint: a pinch of a 4 cm wide part has both fingers
/// 2 cm from a target on its top, yet grasps exactly that point.
inline double DistanceToGraspedSegment(const GraspOutcome& grasp, const Eigen::Vector3d& y_G,
                                       const Eigen::Vector3d& p_W) {
  const double half = grasp.width_m / 2;
  const double along = std::clamp((p_W - grasp.contact_midpoint_W).dot(y_G), -half, half);
  return (grasp.contact_midpoint_W + along * y_G - p_W).norm();
}

class Robot {
 public:
  virtual ~Robot() = default;

  virtual absl::StatusOr<RobotStatus> Status() const = 0;
  /// The camera's intrinsics.
  virtual geometry::PinholeCamera camera() const = 0;

  /// Moves the end effector to X_WE. INVALID_ARGUMENT if out of reach.
  virtual absl::Status MoveEndEffector(const geometry::RigidTransform& X_WE) = 0;
  /// Moves so that the camera ends at X_WC (through the hand-eye extrinsics in use).
  virtual absl::Status MoveCamera(const geometry::RigidTransform& X_WC) = 0;
  /// Captures an RGBD frame at the current pose.
  virtual absl::StatusOr<RgbdFrame> Capture() = 0;
  virtual absl::Status SetGripper(bool closed) = 0;
  /// Executes a grasp with the gripper frame G at X_WG: open the fingers `opening_m` apart (a
  /// pre-shape; <= 0 or beyond the gripper's stroke: fully open), go to the pre-grasp pose
  /// `approach_m` back along G's z axis, approach, close, lift.
  virtual absl::StatusOr<GraspOutcome> ExecuteGrasp(const geometry::RigidTransform& X_WG,
                                                    double approach_m, double opening_m) = 0;
  /// Sets the hand-eye extrinsics X_EC used from now on by MoveCamera() and for the X_WC that
  /// Capture() reports (e.g. the result of a calibration). Allowed while e-stopped.
  /// INVALID_ARGUMENT if X_EC is not a finite rigid transform.
  virtual absl::Status SetHandEyeExtrinsics(const geometry::RigidTransform& X_EC) = 0;
  /// Latches the emergency stop. Never fails, never queued.
  virtual void EStop() = 0;
  /// Clears the e-stop latch (and reopens the gripper).
  virtual absl::Status Reset() = 0;
};

}  // namespace don::robot
