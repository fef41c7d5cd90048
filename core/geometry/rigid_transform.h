#pragma once
// Rigid transforms named by frames (Drake's monogram notation).
//
// `X_AB` is the pose of frame B measured in frame A: p_AQ = X_AB * p_BQ. Compositions check
// themselves by eye: X_WC = X_WE * X_EC. All translations are in metres.
//
// Quaternion convention: whenever a quaternion crosses a file or API boundary it is written in
// (w, x, y, z) order — the DON dataset's `pose_data.yaml` order. Eigen's constructor
// `Eigen::Quaterniond(w, x, y, z)` takes the same order, but its `coeffs()` are (x, y, z, w):
// never use coeffs() for I/O.

#include <array>

#include "Eigen/Geometry"

namespace don::geometry {

/// A rigid transform (rotation + translation), X_AB.
using RigidTransform = Eigen::Isometry3d;

/// Builds X_AB from a unit quaternion given as (w, x, y, z) and a translation in metres.
/// The quaternion is normalised; it must not be zero (checked).
RigidTransform FromQuaternionTranslation(const std::array<double, 4>& quaternion_wxyz,
                                         const Eigen::Vector3d& translation_m);

/// The rotation of X_AB as a unit quaternion (w, x, y, z) with w >= 0.
std::array<double, 4> QuaternionWxyz(const RigidTransform& X_AB);

/// Angle in radians of the relative rotation between two poses in the same frame, in [0, pi].
double RotationAngleBetween(const RigidTransform& X_WA, const RigidTransform& X_WB);

/// Distance in metres between the origins of two poses in the same frame.
double TranslationBetween(const RigidTransform& X_WA, const RigidTransform& X_WB);

/// Camera pose X_WC of a camera at p_WEye looking at p_WTarget, in the OpenCV camera convention
/// (x right, y down, z forward). `up_W` is the world direction that should appear up in the
/// image (it must not be parallel to the viewing direction). `roll_rad` then rotates the camera
/// about its own optical axis (positive turns the image content clockwise).
RigidTransform LookAt(const Eigen::Vector3d& p_WEye, const Eigen::Vector3d& p_WTarget,
                      const Eigen::Vector3d& up_W = Eigen::Vector3d::UnitZ(),
                      double roll_rad = 0.0);

}  // namespace don::geometry
