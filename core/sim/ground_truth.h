#pragma once
// Simulator ground truth on disk, in a scene's `ground_truth/` folder (beside `processed/`,
// never read by training):
//
//   ground_truth/world.yaml                   objects, poses X_WO, deformations, lighting
//   ground_truth/NNNNNN_instance.png          16-bit instance id per pixel (0 = table/none)
//   ground_truth/NNNNNN_depth_100um.png       16-bit noiseless depth in units of 0.1 mm
//   ground_truth/NNNNNN_surface_O.png         16-bit x 3: the point on the undeformed object
//                                             surface in O, encoded as round((p + 0.32768 m)
//                                             / 10 um) per axis (range +-0.327 m, 10 um steps);
//                                             valid where instance > 0
//
// The encodings are lossless to 10 um / 0.1 mm, far below the sensor noise.

#include <filesystem>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/geometry/rigid_transform.h"
#include "core/sim/deformation.h"
#include "core/sim/renderer.h"

namespace don::sim {

struct GroundTruthFrame {
  cv::Mat instance;   ///< CV_16UC1
  cv::Mat depth_m;    ///< CV_32FC1, 0 = nothing
  cv::Mat surface_O;  ///< CV_32FC3, NaN where instance == 0
};

absl::Status WriteGroundTruthFrame(const std::filesystem::path& ground_truth_dir, int index,
                                   const RenderOutput& render);
absl::StatusOr<GroundTruthFrame> ReadGroundTruthFrame(
    const std::filesystem::path& ground_truth_dir, int index);

/// One object of ground_truth/world.yaml (written by SimWorld::WriteDescription).
struct WorldObjectRecord {
  int instance_id = 0;
  std::string name;      ///< library name
  std::string category;
  geometry::RigidTransform X_WO = geometry::RigidTransform::Identity();
  Deformation deformation;
};

/// Reads the objects of a world.yaml. NOT_FOUND when the file is missing, INVALID_ARGUMENT
/// naming the file when it is malformed.
absl::StatusOr<std::vector<WorldObjectRecord>> ReadWorldObjects(
    const std::filesystem::path& world_yaml);

}  // namespace don::sim
