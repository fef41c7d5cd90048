#include "core/sim_robot/sim_robot.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include "absl/strings/str_format.h"
#include "core/common/status_macros.h"

namespace don::robot {

geometry::RigidTransform SimRobotOptions::DefaultX_EC() {
  geometry::RigidTransform X_EC = geometry::RigidTransform::Identity();
  X_EC.translation() = Eigen::Vector3d(0.0, 0.05, 0.10);
  return X_EC;
}

SimRobot::SimRobot(std::unique_ptr<sim::SimWorld> world, const SimRobotOptions& options,
                   sim::DepthSensor sensor)
    : options_(options),
      world_(std::move(world)),
      sensor_(std::move(sensor)),
      X_WE_(geometry::RigidTransform::Identity()),
      rng_(options.seed) {
  true_X_EC_ = options.true_X_EC.value_or(options.X_EC);
  // Home: above the workspace, camera looking down.
  const Eigen::Vector3d centre = world_->workspace_centre_W();
  const geometry::RigidTransform X_WC =
      geometry::LookAt(centre + Eigen::Vector3d(-0.3, 0, 0.5), centre);
  X_WE_ = X_WC * options_.X_EC.inverse();
}

absl::StatusOr<std::unique_ptr<SimRobot>> SimRobot::Create(std::unique_ptr<sim::SimWorld> world,
                                                           const SimRobotOptions& options) {
  if (!world) return absl::InvalidArgumentError("SimRobot needs a world");
  if (!(options.finger_pad_width_m >= 0 && options.finger_pad_width_m <= 0.1 &&
        options.finger_pad_length_m >= 0 &&
        options.finger_pad_length_m <= options.finger_length_m &&
        options.finger_pad_spacing_m >= 0.001 && options.finger_pad_compliance_m >= 0 &&
        options.finger_pad_compliance_m <= 0.01)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "finger pad: width %g m (0 to 0.1), length %g m (0 to the finger's %g m), spacing %g m "
        "(at least 0.001), compliance %g m (0 to 0.01)",
        options.finger_pad_width_m, options.finger_pad_length_m, options.finger_length_m,
        options.finger_pad_spacing_m, options.finger_pad_compliance_m));
  }
  DON_ASSIGN_OR_RETURN(sim::DepthSensor sensor, sim::DepthSensor::Create(options.depth_sensor));
  return std::unique_ptr<SimRobot>(new SimRobot(std::move(world), options, std::move(sensor)));
}

absl::Status SimRobot::CheckNotStopped() const {
  if (estopped_.load()) {
    return absl::FailedPreconditionError("robot is e-stopped; call Reset() first");
  }
  return absl::OkStatus();
}

absl::StatusOr<RobotStatus> SimRobot::Status() const {
  std::lock_guard<std::mutex> lock(mutex_);
  RobotStatus status;
  status.backend = "sim";
  status.estopped = estopped_.load();
  status.gripper_closed = gripper_closed_;
  status.X_WE = X_WE_;
  status.X_EC = options_.X_EC;
  return status;
}

absl::Status SimRobot::MoveEndEffector(const geometry::RigidTransform& X_WE) {
  DON_RETURN_IF_ERROR(CheckNotStopped());
  const Eigen::Vector3d p = X_WE.translation();
  if (!p.allFinite() || !X_WE.linear().allFinite() ||
      std::abs(X_WE.linear().determinant() - 1.0) > 1e-6) {
    return absl::InvalidArgumentError("end-effector pose is not a finite rigid transform");
  }
  if (p.norm() > options_.reach_m) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "end-effector position (%.3f, %.3f, %.3f) is %.3f m from the base, beyond the %.2f m "
        "reach",
        p.x(), p.y(), p.z(), p.norm(), options_.reach_m));
  }
  if (p.z() < 0.01) {
    return absl::InvalidArgumentError(
        absl::StrFormat("end-effector height %.3f m is below the table top", p.z()));
  }
  std::lock_guard<std::mutex> lock(mutex_);
  X_WE_ = X_WE;
  return absl::OkStatus();
}

absl::Status SimRobot::MoveCamera(const geometry::RigidTransform& X_WC) {
  geometry::RigidTransform X_EC;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    X_EC = options_.X_EC;
  }
  return MoveEndEffector(X_WC * X_EC.inverse());
}

absl::Status SimRobot::SetHandEyeExtrinsics(const geometry::RigidTransform& X_EC) {
  if (!X_EC.translation().allFinite() || !X_EC.linear().allFinite() ||
      (X_EC.linear().transpose() * X_EC.linear() - Eigen::Matrix3d::Identity()).norm() > 1e-6 ||
      X_EC.linear().determinant() < 0) {
    return absl::InvalidArgumentError("hand-eye extrinsics X_EC are not a finite rigid transform");
  }
  if (X_EC.translation().norm() > 1.0) {
    return absl::InvalidArgumentError(
        absl::StrFormat("hand-eye extrinsics put the camera %.3f m from the flange (more than 1 m)",
                        X_EC.translation().norm()));
  }
  std::lock_guard<std::mutex> lock(mutex_);
  options_.X_EC = X_EC;
  return absl::OkStatus();
}

absl::StatusOr<RgbdFrame> SimRobot::Capture() {
  DON_RETURN_IF_ERROR(CheckNotStopped());
  std::lock_guard<std::mutex> lock(mutex_);
  RgbdFrame frame;
  frame.X_WC = X_WE_ * options_.X_EC;
  DON_RETURN_IF_ERROR(world_->RenderInto(options_.camera, X_WE_ * true_X_EC_, &last_render_));
  DON_ASSIGN_OR_RETURN(frame.depth_mm, sensor_.Measure(last_render_, options_.camera, &rng_));
  // Colour sensor noise (sigma 2 grey levels).
  cv::Mat noise(last_render_.rgb.size(), CV_16SC3);
  cv::theRNG().state = rng_();
  cv::randn(noise, 0, 2.0);
  cv::Mat rgb16;
  last_render_.rgb.convertTo(rgb16, CV_16SC3);
  rgb16 += noise;
  rgb16.convertTo(frame.rgb, CV_8UC3);
  clock_ns_ += 33'333'333;
  frame.timestamp_ns = clock_ns_;
  return frame;
}

absl::Status SimRobot::SetGripper(bool closed) {
  DON_RETURN_IF_ERROR(CheckNotStopped());
  std::lock_guard<std::mutex> lock(mutex_);
  gripper_closed_ = closed;
  return absl::OkStatus();
}

absl::StatusOr<GraspOutcome> SimRobot::ExecuteGrasp(const geometry::RigidTransform& X_WG,
                                                    double approach_m, double opening_m) {
  DON_RETURN_IF_ERROR(CheckNotStopped());
  if (approach_m < 0 || approach_m > 0.5) {
    return absl::InvalidArgumentError(
        absl::StrFormat("approach distance %.3f m outside [0, 0.5]", approach_m));
  }
  const Eigen::Vector3d z_G = X_WG.linear().col(2);  // approach
  const Eigen::Vector3d y_G = X_WG.linear().col(1);  // closing axis
  const Eigen::Vector3d p_WG = X_WG.translation();
  if (!std::isfinite(opening_m)) {
    return absl::InvalidArgumentError("gripper opening is not finite");
  }
  const double half_open =
      (opening_m > 0 ? std::min(opening_m, options_.gripper_max_opening_m)
                     : options_.gripper_max_opening_m) / 2;
  // The flange sits finger_length behind the fingertips; it must be reachable.
  geometry::RigidTransform X_WFlange = X_WG;
  X_WFlange.translation() = p_WG - z_G * options_.finger_length_m;
  DON_RETURN_IF_ERROR(MoveEndEffector(X_WFlange));

  // The pad's sample offsets in G: x across the finger, z from the tip back toward the palm.
  std::vector<Eigen::Vector2d> pad_xz;
  {
    const double spacing = std::max(options_.finger_pad_spacing_m, 1e-4);
    const int nx = 1 + static_cast<int>(std::ceil(options_.finger_pad_width_m / spacing - 1e-9));
    const int nz = 1 + static_cast<int>(std::ceil(options_.finger_pad_length_m / spacing - 1e-9));
    for (int i = 0; i < nx; ++i) {
      const double x = nx == 1 ? 0.0 : options_.finger_pad_width_m * (i / (nx - 1.0) - 0.5);
      for (int k = 0; k < nz; ++k) {
        const double z = nz == 1 ? 0.0 : -options_.finger_pad_length_m * k / (nz - 1.0);
        pad_xz.emplace_back(x, z);
      }
    }
  }
  const Eigen::Vector3d x_G = X_WG.linear().col(0);

  std::lock_guard<std::mutex> lock(mutex_);
  GraspOutcome outcome;
  // 1. Approach: the fingertips (across the pad's width) and the palm sweep along +z_G;
  // anything hit is a collision.
  const Eigen::Vector3d palm_W = p_WG - z_G * options_.finger_length_m;
  std::vector<Eigen::Vector3d> sweep_starts = {palm_W - approach_m * z_G};
  for (const Eigen::Vector2d& xz : pad_xz) {
    if (xz.y() != 0.0) continue;  // the tip row
    for (double side : {1.0, -1.0}) {
      sweep_starts.push_back(p_WG + side * half_open * y_G + xz.x() * x_G - approach_m * z_G);
    }
  }
  for (const Eigen::Vector3d& start : sweep_starts) {
    const sim::Renderer::Hit hit = world_->CastRay(start, z_G);
    if (hit.hit && hit.distance_m < approach_m) {
      outcome.detail =
          absl::StrFormat("collision during approach with %s at %.3f m",
                          hit.instance_id == 0 ? std::string("the table")
                                               : absl::StrFormat("object %d", hit.instance_id),
                          hit.distance_m);
      gripper_closed_ = true;
      return outcome;
    }
  }
  // 2. Close: each finger's pad moves toward the other along the closing axis until its first
  // touch; the contact patch is every pad ray within the compliance of that touch.
  gripper_closed_ = true;
  const double max_travel = 2 * half_open;
  struct Patch {
    bool touched = false;
    double travel = 0;  // to the first touch
    int instance_id = -1;
    bool mixed = false;  // the patch touches two instances
    int rays = 0;
    Eigen::Vector3d p_W = Eigen::Vector3d::Zero(), p_O = Eigen::Vector3d::Zero(),
                    normal_W = Eigen::Vector3d::Zero();
  };
  auto close_finger = [&](double side) {
    // side +1: the finger at +y_G, moving along -y_G.
    std::vector<sim::Renderer::Hit> hits;
    Patch patch;
    patch.travel = max_travel;
    for (const Eigen::Vector2d& xz : pad_xz) {
      const Eigen::Vector3d origin = p_WG + side * half_open * y_G + xz.x() * x_G + xz.y() * z_G;
      hits.push_back(world_->CastRay(origin, -side * y_G));
      if (hits.back().hit && hits.back().distance_m <= max_travel) {
        patch.touched = true;
        patch.travel = std::min(patch.travel, hits.back().distance_m);
      }
    }
    if (!patch.touched) return patch;
    for (const sim::Renderer::Hit& hit : hits) {
      if (!hit.hit || hit.distance_m > patch.travel + options_.finger_pad_compliance_m) continue;
      if (patch.instance_id >= 0 && hit.instance_id != patch.instance_id) patch.mixed = true;
      if (patch.instance_id < 0 || hit.instance_id == 0) patch.instance_id = hit.instance_id;
      ++patch.rays;
      patch.p_W += hit.p_W;
      patch.p_O += hit.p_O_rest;
      patch.normal_W += hit.normal_W;
    }
    patch.p_W /= patch.rays;
    patch.p_O /= patch.rays;
    patch.normal_W.normalize();
    return patch;
  };
  const Patch left = close_finger(1.0);
  const Patch right = close_finger(-1.0);
  if (!left.touched || !right.touched || left.travel + right.travel > max_travel) {
    outcome.detail = "fingers closed on nothing";
    return outcome;
  }
  if (left.instance_id == 0 || right.instance_id == 0) {
    outcome.detail = "a finger touched the table";
    return outcome;
  }
  if (left.mixed || right.mixed || left.instance_id != right.instance_id) {
    outcome.detail = "fingers touched two different objects";
    return outcome;
  }
  outcome.contact = true;
  outcome.object_instance_id = left.instance_id;
  for (const auto& object : world_->objects()) {
    if (object.instance_id == left.instance_id) outcome.object_name = object.model->name;
  }
  outcome.contact_midpoint_W = 0.5 * (left.p_W + right.p_W);
  outcome.contact_midpoint_O = 0.5 * (left.p_O + right.p_O);
  outcome.width_m = max_travel - left.travel - right.travel;
  // 3. Antipodal: each finger pushes along its closing direction; the patch's mean surface
  // normal (facing the finger) must lie within the friction cone around the opposite of that
  // direction.
  const double cos_cone = std::cos(options_.friction_cone_rad);
  const double left_alignment = left.normal_W.dot(y_G);     // finger moves along -y_G
  const double right_alignment = right.normal_W.dot(-y_G);  // finger moves along +y_G
  if (left_alignment < cos_cone || right_alignment < cos_cone) {
    outcome.detail = absl::StrFormat(
        "contact not antipodal: normals %.0f and %.0f degrees off the closing axis (cone %.0f; "
        "patches of %d and %d rays, %.0f and %.0f mm from the fingertips)",
        std::acos(std::clamp(left_alignment, -1.0, 1.0)) * 180 / M_PI,
        std::acos(std::clamp(right_alignment, -1.0, 1.0)) * 180 / M_PI,
        options_.friction_cone_rad * 180 / M_PI, left.rays, right.rays,
        std::max(0.0, 1e3 * (p_WG - left.p_W).dot(z_G)),
        std::max(0.0, 1e3 * (p_WG - right.p_W).dot(z_G)));
    return outcome;
  }
  outcome.held = true;
  return outcome;
}

absl::Status SimRobot::Reset() {
  std::lock_guard<std::mutex> lock(mutex_);
  estopped_.store(false);
  gripper_closed_ = false;
  return absl::OkStatus();
}

}  // namespace don::robot
