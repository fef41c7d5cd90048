#include "core/sim/keypoints.h"

#include <algorithm>
#include <limits>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"

namespace don::sim {
namespace {

/// A rule picks the vertex of the rest mesh inside `region` (normalised bounding-box
/// coordinates, see the header) that lies farthest along `direction` (in O). Near-ties (flat
/// extremes such as the back of a heel) go to the region's centre line: among the vertices
/// within 5 mm of the extreme, the one nearest the line through the region's centre along the
/// direction, so that "the heel" is the middle of the heel, not one of its corners.
struct KeypointRule {
  const char* name;
  float direction[3];
  float region_min[3];
  float region_max[3];
};

struct ObjectRules {
  const char* object;
  std::vector<KeypointRule> rules;
};

// The rules, per mesh; procedural variants (bootie_noise, ...) share their mesh's rules.
// Directions and regions are in O (x, y, z); regions in normalised box coordinates.

// Shoes. Every shoe model of the library is a PAIR, side by side along x, toes toward -y and
// heels toward +y (the mocassin after its catalog rotation). The keypoints are those of the
// shoe at +x (region x in [0.5, 1]); the other shoe of the pair has the same parts. The
// `*_single` objects are that +x shoe alone (region x in [0, 1]).
struct ShoeShape {
  float x_min = 0.5f;     ///< where the +x shoe starts (normalised x)
  float heel_top = 0.45f;  ///< the heel is the rearmost point below this (normalised z)
  float toe_top = 0.45f;   ///< the toe is the frontmost point below this
  float collar_bottom = 0.5f;  ///< opening_back: the rear top above this; < 0: no opening
};

std::vector<KeypointRule> ShoeRules(const ShoeShape& shape) {
  std::vector<KeypointRule> rules = {
      // Rearmost point of the lower part (the back of the heel).
      {"heel", {0, 1, 0}, {shape.x_min, 0, 0}, {1, 1, shape.heel_top}},
      // Frontmost point of the lower part (the tip of the toe).
      {"toe", {0, -1, 0}, {shape.x_min, 0, 0}, {1, 1, shape.toe_top}},
  };
  if (shape.collar_bottom >= 0) {
    // Rear top of the opening (the collar above the heel).
    rules.push_back(
        {"opening_back", {0, 1, 1}, {shape.x_min, 0.5f, shape.collar_bottom}, {1, 1, 1}});
  }
  return rules;
}

const std::vector<ObjectRules>& AllRules() {
  static const auto* rules = [] {
    auto* all = new std::vector<ObjectRules>;
    for (const char* name : {"sneakers", "mocassin", "mocassin_noise"}) {
      all->push_back({name, ShoeRules({})});
    }
    for (const char* name : {"sneakers_single", "mocassin_single"}) {
      all->push_back({name, ShoeRules({0.0f})});
    }
    for (const char* name : {"bootie", "bootie_noise"}) {
      all->push_back({name, ShoeRules({0.5f, 0.3f, 0.3f, 0.6f})});
    }
    all->push_back({"bootie_single", ShoeRules({0.0f, 0.3f, 0.3f, 0.6f})});
    // High heels: the back of the heel is high above the stiletto's tip, and the other shoe
    // of the pair leans across x = 0.
    for (const char* name : {"woman_shoes", "woman_shoes_stripes"}) {
      all->push_back({name, ShoeRules({0.6f, 0.7f, 0.3f, 0.5f})});
    }
    all->push_back({"woman_shoes_single", ShoeRules({0.0f, 0.7f, 0.3f, 0.5f})});
    // Slides: open at the back, no collar.
    for (const char* name : {"slippers", "slippers_checker"}) {
      all->push_back({name, ShoeRules({0.5f, 0.5f, 0.5f, -1})});
    }
    all->push_back({"slippers_single", ShoeRules({0.0f, 0.5f, 0.5f, -1})});
    // Mugs: "handle" is the handle's outermost point, "rim_handle_side" the rim above it and
    // "rim_front" the rim opposite the handle (the side a person faces when holding it).
    for (const char* name : {"coffee_mug", "coffee_mug_noise"}) {  // handle toward -y
      all->push_back({name,
                      {{"handle", {0, -1, 0}, {0, 0, 0.15f}, {1, 1, 0.85f}},
                       {"rim_handle_side", {0, -1, 0}, {0, 0.3f, 0.95f}, {1, 1, 1}},
                       {"rim_front", {0, 1, 0}, {0, 0.3f, 0.95f}, {1, 1, 1}}}});
    }
    for (const char* name : {"mug"}) {  // handle toward +x (the body ends at x ~ 0.8)
      all->push_back({name,
                      {{"handle", {1, 0, 0}, {0, 0, 0.15f}, {1, 1, 0.85f}},
                       {"rim_handle_side", {1, 0, 0}, {0, 0, 0.95f}, {0.8f, 1, 1}},
                       {"rim_front", {-1, 0, 0}, {0, 0, 0.95f}, {0.8f, 1, 1}}}});
    }
    // (coffee_cup_tall, a lidded paper cup without a handle, has no defined front.)
    for (const char* name : {"cup", "coffee_cup"}) {  // on a saucer, handle toward +x
      all->push_back({name,
                      {{"handle", {1, 0, 0}, {0, 0, 0.35f}, {1, 1, 0.9f}},
                       {"rim_handle_side", {1, 0, 0}, {0, 0, 0.96f}, {1, 1, 1}},
                       {"rim_front", {-1, 0, 0}, {0, 0, 0.96f}, {1, 1, 1}}}});
    }
    // Hats: "crown_top" is the highest point; the cap's visor points toward -y.
    for (const char* name : {"cap"}) {
      all->push_back({name,
                      {{"crown_top", {0, 0, 1}, {0, 0, 0}, {1, 1, 1}},
                       {"visor_tip", {0, -1, 0}, {0, 0, 0}, {1, 1, 1}},
                       {"back", {0, 1, 0}, {0, 0, 0}, {1, 1, 0.5f}}}});
    }
    for (const char* name : {"hat", "hat_stripes", "helmet"}) {
      all->push_back({name, {{"crown_top", {0, 0, 1}, {0, 0, 0}, {1, 1, 1}}}});
    }
    return all;
  }();
  return *rules;
}

const ObjectRules* RulesFor(const std::string& object) {
  for (const auto& entry : AllRules()) {
    if (object == entry.object) return &entry;
  }
  return nullptr;
}

}  // namespace

bool HasKeypoints(const std::string& object_name) { return RulesFor(object_name) != nullptr; }

std::vector<std::string> ObjectsWithKeypoints() {
  std::vector<std::string> names;
  for (const auto& entry : AllRules()) names.push_back(entry.object);
  std::sort(names.begin(), names.end());
  return names;
}

std::vector<std::string> KeypointNames(const std::string& object_name) {
  std::vector<std::string> names;
  if (const ObjectRules* rules = RulesFor(object_name)) {
    for (const auto& rule : rules->rules) names.push_back(rule.name);
  }
  return names;
}

absl::StatusOr<std::vector<ObjectKeypoint>> ComputeKeypoints(const ObjectModel& model) {
  const ObjectRules* rules = RulesFor(model.name);
  if (rules == nullptr) {
    return absl::NotFoundError(absl::StrCat("object '", model.name,
                                            "' has no keypoint definitions; objects with them: ",
                                            absl::StrJoin(ObjectsWithKeypoints(), ", ")));
  }
  const Eigen::AlignedBox3f box = model.mesh.Bounds();
  const Eigen::Vector3f size = box.sizes();
  std::vector<ObjectKeypoint> keypoints;
  for (const KeypointRule& rule : rules->rules) {
    const Eigen::Vector3f direction =
        Eigen::Vector3f(rule.direction[0], rule.direction[1], rule.direction[2]).normalized();
    const Eigen::Vector3f lo = box.min() + Eigen::Vector3f(rule.region_min[0], rule.region_min[1],
                                                           rule.region_min[2])
                                               .cwiseProduct(size);
    const Eigen::Vector3f hi = box.min() + Eigen::Vector3f(rule.region_max[0], rule.region_max[1],
                                                           rule.region_max[2])
                                               .cwiseProduct(size);
    const Eigen::Vector3f centre = (lo + hi) / 2;
    // The extreme along `direction` in the region.
    float extreme = -std::numeric_limits<float>::infinity();
    for (const auto& v : model.mesh.vertices) {
      if ((v.array() >= lo.array()).all() && (v.array() <= hi.array()).all()) {
        extreme = std::max(extreme, direction.dot(v));
      }
    }
    if (!std::isfinite(extreme)) {
      return absl::InternalError(absl::StrCat("keypoint '", rule.name, "' of '", model.name,
                                              "': no vertex in its region"));
    }
    // Among the vertices within 5 mm of the extreme, the one nearest the region's centre line
    // (the line through its centre along `direction`).
    constexpr float kTieM = 0.005f;
    int best = -1;
    float best_off_axis = std::numeric_limits<float>::infinity();
    for (size_t i = 0; i < model.mesh.vertices.size(); ++i) {
      const Eigen::Vector3f& v = model.mesh.vertices[i];
      if (!(v.array() >= lo.array()).all() || !(v.array() <= hi.array()).all()) continue;
      if (direction.dot(v) < extreme - kTieM) continue;
      const Eigen::Vector3f offset = v - centre;
      const float off_axis = (offset - direction.dot(offset) * direction).norm();
      if (off_axis < best_off_axis) {
        best_off_axis = off_axis;
        best = static_cast<int>(i);
      }
    }
    keypoints.push_back({rule.name, best, model.mesh.vertices[static_cast<size_t>(best)]});
  }
  return keypoints;
}

absl::StatusOr<ObjectKeypoint> FindKeypoint(const std::vector<ObjectKeypoint>& keypoints,
                                            const std::string& object_name,
                                            const std::string& name) {
  std::vector<std::string> names;
  for (const auto& keypoint : keypoints) {
    if (keypoint.name == name) return keypoint;
    names.push_back(keypoint.name);
  }
  return absl::NotFoundError(absl::StrCat("object '", object_name, "' has no keypoint '", name,
                                          "'; its keypoints: ",
                                          names.empty() ? "none" : absl::StrJoin(names, ", ")));
}

}  // namespace don::sim
