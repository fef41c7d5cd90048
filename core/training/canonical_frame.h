#pragma once
// Cross-instance correspondences from the reconstructions alone, for class-consistent training
// (the "consistent" mode of paper §4.1 on networks trained from scratch).
//
// Why: the paper's class-general descriptors come from training on several instances with
// within-scene pairs only, starting from ImageNet weights. A network trained from scratch in
// minutes learns each instance's colours instead, and its descriptors of one instance say
// nothing about another (docs/results.md, "Scenarios ii and iii"). This file gives the training
// explicit, approximate matches between instances, derived from what the robot measured.
//
// Canonical frame K of an object in one scene (from its masked, back-projected depth in W):
//   z_K = z_W (the table's normal: W is the robot's base frame, z up);
//   x_K = the principal axis of the points' horizontal spread (a shoe's heel-toe line);
//   y_K = z_K x x_K, or its opposite (K may be a reflection, so left and right shoes align);
//   origin = the bottom centre of the points' box in K; `extent` = the box's sides.
// A point's normalised coordinates are q = (R_KW (p_W - origin_W)) ./ extent, in
// [-0.5, 0.5] x [-0.5, 0.5] x [0, 1] on the object: the same q on two instances is "the same
// place" after stretching one box onto the other.
//
// The axes' signs are ambiguous (PCA gives a line, not a direction). AlignCanonicalFrame picks,
// of the four sign choices of x_K and y_K, the one whose normalised points are nearest (mean
// symmetric chamfer distance) to a reference scene's: objects of a class share an asymmetric
// shape (a shoe is taller at the heel), so the right choice has the smallest distance.
//
// Matches between frame A (scene of instance 1) and frame B (instance 2): each sampled object
// pixel of A with depth goes to q_a; its match is B's object pixel whose q_b is nearest, kept when
// |q_a - q_b| <= max_distance. A's pixels whose counterpart B does not see find nothing that
// near (B sees another side), so most of them are dropped rather than matched wrongly.
//
// Units: metres in W; q is unitless. Thread-safety: plain functions and values.

#include <random>
#include <vector>

#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "core/training/correspondence_finder.h"
#include "core/training/dataset.h"

namespace don::training {

struct CanonicalFrame {
  Eigen::Matrix3d R_KW = Eigen::Matrix3d::Identity();  ///< rows: x_K, y_K, z_K in W
  Eigen::Vector3d origin_W = Eigen::Vector3d::Zero();  ///< the box's bottom centre
  Eigen::Vector3d extent = Eigen::Vector3d::Ones();    ///< box sides along x_K, y_K, z_K (m)

  /// Normalised coordinates of a point in W.
  Eigen::Vector3d Normalize(const Eigen::Vector3d& p_W) const {
    return (R_KW * (p_W - origin_W)).cwiseQuotient(extent);
  }
};

/// The object points of a frame in W: every `stride`-th row and column of its masked pixels
/// with depth, back-projected through its camera and X_WC. INVALID_ARGUMENT for a bad frame.
absl::StatusOr<std::vector<Eigen::Vector3d>> ObjectPointsW(const FrameGeometry& frame,
                                                           int stride = 1);

/// The canonical frame of an object from its points in W (see the file comment), with
/// y_K = z_K x x_K. Sides shorter than 1 mm are taken as 1 mm. INVALID_ARGUMENT for fewer than
/// 10 points or a non-finite point.
absl::StatusOr<CanonicalFrame> EstimateCanonicalFrame(const std::vector<Eigen::Vector3d>& points_W);

/// Mean symmetric chamfer distance between two point sets in normalised coordinates (each
/// set through its own frame). Empty sets give infinity.
double NormalizedChamferDistance(const CanonicalFrame& frame_a,
                                 const std::vector<Eigen::Vector3d>& points_a_W,
                                 const CanonicalFrame& frame_b,
                                 const std::vector<Eigen::Vector3d>& points_b_W);

/// `frame` with the signs of x_K and y_K that bring its normalised points nearest the
/// reference's; `chamfer` (optional) receives that distance.
CanonicalFrame AlignCanonicalFrame(const CanonicalFrame& frame,
                                   const std::vector<Eigen::Vector3d>& points_W,
                                   const CanonicalFrame& reference,
                                   const std::vector<Eigen::Vector3d>& reference_points_W,
                                   double* chamfer = nullptr);

/// Up to `max_samples` matches from A's object pixels to B's (see the file comment).
/// INVALID_ARGUMENT for a bad frame, max_samples < 1 or max_distance <= 0.
absl::StatusOr<Correspondences> FindCanonicalCorrespondences(
    const FrameGeometry& a, const CanonicalFrame& frame_a, const FrameGeometry& b,
    const CanonicalFrame& frame_b, int max_samples, double max_distance, std::mt19937* rng);

/// The canonical frames of a dataset's scenes, all aligned to scene 0's.
struct SceneCanonicalFrames {
  std::vector<CanonicalFrame> frames;  ///< one per scene
  std::vector<double> chamfer;         ///< each scene's distance to scene 0 after alignment
  std::vector<int> points;             ///< object points each frame was estimated from
};

/// Per scene: the object points of up to `frames_per_scene` evenly spaced frames (every second
/// pixel), randomly thinned to `max_points`, give its frame, aligned to scene 0's.
/// FAILED_PRECONDITION naming the scene when one has fewer than 10 object points.
absl::StatusOr<SceneCanonicalFrames> ComputeSceneCanonicalFrames(const TrainingDataset& dataset,
                                                                 int frames_per_scene = 12,
                                                                 int max_points = 1500,
                                                                 uint32_t seed = 1);

}  // namespace don::training
