#pragma once
// Cross-instance keypoints of the object library: named points (a shoe's heel and toe, a mug's
// handle, a hat's brim front) defined once on each canonical model, so that "the heel" of one
// shoe can be compared with "the heel" of another (class-general correspondence, paper §5.3 and
// the scenario (ii) of GraspPoint). Simulator ground truth: evaluation and tests read it,
// training never does.
//
// Frames and units: a keypoint is a point of the model's REST surface in its object frame O
// (metres, z up, origin at the bottom centre; see mesh.h). Each keypoint is attached to one
// mesh vertex (vertex identity is what the ground truth is built on, see mesh.h), so that
// placing and deforming the object carries it exactly as it carries the surface: its position
// in W is X_WO * Deform(p_O), the same map the renderer applies to the vertices.
//
// Definition: each curated model has a list of rules in its own frame. A rule picks, among the
// rest vertices inside a region of the bounding box (given in normalised box coordinates, 0 at
// the box's minimum and 1 at its maximum on each axis), the vertex that lies farthest along a
// direction in O: "the heel" is the rearmost vertex of the lower half of the shoe. The rules
// were checked by eye on renders of every model (`don keypoints --out DIR`).
//
// Thread-safe: plain functions of immutable data.

#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "core/sim/mesh.h"

namespace don::sim {

/// One named keypoint of a rest model, in O.
struct ObjectKeypoint {
  std::string name;      ///< e.g. "heel"; the same name means the same part across a category
  int vertex_index = -1;  ///< the mesh vertex it is attached to
  Eigen::Vector3f p_O = Eigen::Vector3f::Zero();  ///< rest position (= that vertex), metres
};

/// True when the library object `object_name` has keypoint definitions.
bool HasKeypoints(const std::string& object_name);

/// The names of the objects that have keypoints, sorted.
std::vector<std::string> ObjectsWithKeypoints();

/// The keypoint names defined for `object_name` (empty when it has none), in definition order.
std::vector<std::string> KeypointNames(const std::string& object_name);

/// Computes the keypoints of a loaded library model (by model.name) from its rest mesh.
/// NOT_FOUND when the object has no keypoint definitions (the message lists those that do);
/// INTERNAL when a rule's region holds no vertex (the rule and the model disagree).
absl::StatusOr<std::vector<ObjectKeypoint>> ComputeKeypoints(const ObjectModel& model);

/// The keypoint called `name` among `keypoints`; NOT_FOUND naming it, the object and the valid
/// names otherwise.
absl::StatusOr<ObjectKeypoint> FindKeypoint(const std::vector<ObjectKeypoint>& keypoints,
                                            const std::string& object_name,
                                            const std::string& name);

}  // namespace don::sim
