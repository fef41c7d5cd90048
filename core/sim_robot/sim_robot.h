#pragma once
// The simulated robot: owns a SimWorld, renders its wrist camera through the Embree renderer and
// a Carmine-like depth noise model, and simulates parallel-jaw grasps by ray casting.
//
// The arm is idealised: any end-effector pose within `reach_m` of the base and above the table
// is reachable, and moves are instantaneous. The simulated clock advances by 1/30 s per capture.
// Thread-safe (an internal mutex; EStop is lock-free).

#include <atomic>
#include <memory>
#include <mutex>
#include <optional>
#include <random>

#include "core/robot/robot.h"
#include "core/sim/depth_sensor.h"
#include "core/sim/world.h"

namespace don::robot {

struct SimRobotOptions {
  geometry::PinholeCamera camera = geometry::PinholeCamera::Carmine();
  /// Camera on the wrist: X_EC. Default: 10 cm ahead of the flange, looking along E's z.
  geometry::RigidTransform X_EC = DefaultX_EC();
  /// Simulation only: where the camera is physically mounted, when that differs from the
  /// nominal X_EC above (an uncalibrated wrist camera). Images are rendered from
  /// X_WE * true_X_EC while poses are reported through the X_EC in use. Unset: X_EC.
  std::optional<geometry::RigidTransform> true_X_EC;
  sim::DepthSensor::Options depth_sensor;
  uint32_t seed = 1;
  double reach_m = 1.6;
  double gripper_max_opening_m = 0.085;
  double finger_length_m = 0.045;  ///< how far the fingertips reach beyond G's origin along -z
  /// Friction cone half-angle for an antipodal hold (atan of the friction coefficient).
  double friction_cone_rad = 0.6;
  /// Each finger's contact pad: its inner face, finger_pad_width_m along x_G by
  /// finger_pad_length_m from the fingertip back along -z_G, sampled by rays about
  /// finger_pad_spacing_m apart. Closing stops at the pad's first touch; the pad's rubber gives
  /// finger_pad_compliance_m, so every ray within that of the first touch is in contact. The
  /// hold test uses the contact rays' mean normal (the pad's resultant contact force direction).
  /// Width and length 0: a single ray at the fingertip centre (the model before 2026-12-16).
  double finger_pad_width_m = 0.02;
  double finger_pad_length_m = 0.02;
  double finger_pad_spacing_m = 0.005;
  double finger_pad_compliance_m = 0.0015;

  static geometry::RigidTransform DefaultX_EC();
};

class SimRobot : public Robot {
 public:
  static absl::StatusOr<std::unique_ptr<SimRobot>> Create(std::unique_ptr<sim::SimWorld> world,
                                                          const SimRobotOptions& options = {});

  absl::StatusOr<RobotStatus> Status() const override;
  geometry::PinholeCamera camera() const override { return options_.camera; }
  absl::Status MoveEndEffector(const geometry::RigidTransform& X_WE) override;
  absl::Status MoveCamera(const geometry::RigidTransform& X_WC) override;
  absl::StatusOr<RgbdFrame> Capture() override;
  absl::Status SetGripper(bool closed) override;
  absl::StatusOr<GraspOutcome> ExecuteGrasp(const geometry::RigidTransform& X_WG,
                                            double approach_m, double opening_m) override;
  absl::Status SetHandEyeExtrinsics(const geometry::RigidTransform& X_EC) override;
  void EStop() override { estopped_.store(true); }
  absl::Status Reset() override;

  /// Simulation only: the world (to rearrange objects between scenes) and the last capture's
  /// ground truth. Callers must not mutate the world while another thread captures.
  sim::SimWorld& world() { return *world_; }
  /// Simulation only: restarts the sensor noise from `seed`, so that an evaluation can give
  /// each trial its own noise whatever the trials before it captured (paired comparisons of
  /// methods that capture different numbers of frames).
  void ReseedNoise(uint32_t seed) {
    std::lock_guard<std::mutex> lock(mutex_);
    rng_.seed(seed);
  }
  /// Ground truth of the last Capture(): noiseless depth, instance ids and surface points.
  const sim::RenderOutput& last_ground_truth() const { return last_render_; }

 private:
  SimRobot(std::unique_ptr<sim::SimWorld> world, const SimRobotOptions& options,
           sim::DepthSensor sensor);
  absl::Status CheckNotStopped() const;

  SimRobotOptions options_;  ///< options_.X_EC: the extrinsics in use (guarded by mutex_)
  geometry::RigidTransform true_X_EC_;  ///< the physical mount
  std::unique_ptr<sim::SimWorld> world_;
  sim::DepthSensor sensor_;
  mutable std::mutex mutex_;
  std::atomic<bool> estopped_{false};
  bool gripper_closed_ = false;
  geometry::RigidTransform X_WE_;
  std::mt19937 rng_;
  int64_t clock_ns_ = 1'700'000'000'000'000'000LL;
  sim::RenderOutput last_render_;
};

}  // namespace don::robot
