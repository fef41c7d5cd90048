#pragma once
// Smooth, bounded, non-rigid deformations of an object's rest shape.
//
// All deformations act in the object frame O (metres, z up, origin at the bottom centre; see
// mesh.h) and map rest vertex i to deformed vertex i, so vertex identity is kept and the ground
// truth "which point of the undeformed surface is this" stays exact. Each keeps the bottom on
// the plane z = 0 (the object still rests on the table):
//
// - squash: z' = s z, (x', y') = (x, y) / sqrt(s)           (volume-preserving, s in (0, 1])
// - twist about the vertical axis: rotate (x, y) by twist_rad * z / height
// - bend in the table plane along the object's long horizontal axis a (radius R = 1/k):
//   with t = coordinate along a and n the coordinate across it, the axis is mapped onto a
//   circle: t' = (R - n) sin(t / R), n' = R - (R - n) cos(t / R). The bend angle over the
//   object's length L is k L radians.
// Applied in the order squash, twist, bend.

#include <random>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "Eigen/Geometry"

namespace don::sim {

struct Deformation {
  double squash = 1.0;              ///< vertical scale s in [0.5, 1]
  double twist_rad = 0.0;           ///< twist over the full height
  double bend_curvature_per_m = 0.0;  ///< k = 1/R; 0 = straight

  bool IsIdentity() const {
    return squash == 1.0 && twist_rad == 0.0 && bend_curvature_per_m == 0.0;
  }
  std::string DebugString() const;

  /// A random deformation of bounded size: |twist| <= strength * 35 deg, bend angle over the
  /// object's length <= strength * 50 deg, squash >= 1 - strength * 0.25. strength in [0, 1].
  static Deformation Random(double strength, double object_length_m, std::mt19937* rng);
};

/// Deforms rest vertices (object frame O). `rest_bounds` is the rest shape's bounding box (it
/// fixes the height for the twist and the long axis for the bend).
std::vector<Eigen::Vector3f> Deform(const std::vector<Eigen::Vector3f>& rest_vertices,
                                    const Eigen::AlignedBox3f& rest_bounds,
                                    const Deformation& deformation);

}  // namespace don::sim
