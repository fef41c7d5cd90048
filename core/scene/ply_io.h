#pragma once
// Minimal PLY reader/writer for point clouds and triangle meshes (vertex x, y, z as float or
// double; optional per-vertex uchar red, green, blue; faces as vertex_indices lists). Binary
// little-endian and ASCII files are read; binary little-endian is written.
// Units are whatever the file holds (the DON dataset: metres, world frame W).

#include <array>
#include <filesystem>
#include <vector>

#include "Eigen/Core"
#include "absl/status/statusor.h"

namespace don::scene {

struct PlyData {
  std::vector<Eigen::Vector3f> vertices;
  std::vector<std::array<unsigned char, 3>> colours;  ///< empty or one RGB per vertex
  std::vector<Eigen::Vector3i> triangles;             ///< empty for a point cloud
};

absl::StatusOr<PlyData> ReadPly(const std::filesystem::path& path);
absl::Status WritePly(const PlyData& data, const std::filesystem::path& path);

}  // namespace don::scene
