#pragma once
// A scene log on disk in the layout of the original Dense Object Nets dataset.
//
//   <scene>/processed/images/NNNNNN_rgb.png         8-bit RGB
//   <scene>/processed/images/NNNNNN_depth.png       16-bit depth, millimetres, 0 = invalid
//   <scene>/processed/images/camera_info.yaml       intrinsics (ROS CameraInfo style)
//   <scene>/processed/images/pose_data.yaml         {index: {camera_to_world: {quaternion:
//                                                   {w,x,y,z}, translation: {x,y,z}}, ...}}
//   <scene>/processed/image_masks/NNNNNN_mask.png   object mask, 0/1 (instance ids when several)
//   <scene>/processed/rendered_images/NNNNNN_depth.png  depth rendered from the reconstruction
//   <scene>/processed/fusion_mesh.ply               reconstruction
//   <scene>/scene_info.yaml                         optional: {object_labels: [name, ...]},
//                                                   what the operator placed in the scene (as
//                                                   the original dataset's per-object scene
//                                                   lists); used by cross-object training
//
// Conventions written down once:
// - `camera_to_world` in pose_data.yaml is X_WC (pose of camera C in world W), quaternion order
//   (w, x, y, z); camera frame is OpenCV's (x right, y down, z forward).
// - In memory, colour images are CV_8UC3 in RGB order (converted from/to OpenCV's BGR at I/O);
//   depth images are CV_16UC1 in millimetres; masks CV_8UC1.
// - Frames are listed from pose_data.yaml; a pose may exist without its images (the original
//   logs list every pose but ship only some frames), so image reads check for the file.
//
// Not thread-safe for concurrent writers; concurrent reads are fine.

#include <cstdint>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/geometry/camera.h"
#include "core/geometry/rigid_transform.h"
#include "opencv2/core.hpp"

namespace don::scene {

/// One entry of pose_data.yaml.
struct FrameRecord {
  int index = 0;
  geometry::RigidTransform X_WC = geometry::RigidTransform::Identity();
  std::string rgb_filename;    ///< relative to processed/images
  std::string depth_filename;  ///< relative to processed/images
  int64_t timestamp_ns = 0;
};

/// Zero-padded six-digit frame stem, e.g. 12 -> "000012".
std::string FrameStem(int index);

/// Reads a ROS-style camera_info.yaml (camera_matrix, distortion_coefficients, image size).
absl::StatusOr<geometry::PinholeCamera> ReadCameraInfo(const std::filesystem::path& path);
/// Writes a ROS-style camera_info.yaml that ReadCameraInfo (and the original code) reads.
absl::Status WriteCameraInfo(const geometry::PinholeCamera& camera,
                             const std::filesystem::path& path);
/// Reads pose_data.yaml into records sorted by frame index.
absl::StatusOr<std::vector<FrameRecord>> ReadPoseData(const std::filesystem::path& path);
/// Writes records as pose_data.yaml (atomically: temp file + rename).
absl::Status WritePoseData(const std::vector<FrameRecord>& records,
                           const std::filesystem::path& path);

class SceneLog {
 public:
  /// Opens an existing scene folder (the folder that contains `processed/`).
  static absl::StatusOr<SceneLog> Open(const std::filesystem::path& scene_dir);
  /// Creates a new, empty scene with the given camera. Fails with ALREADY_EXISTS if the scene
  /// already has frames, and with a clear message if the folder cannot be created.
  static absl::StatusOr<SceneLog> Create(const std::filesystem::path& scene_dir,
                                         const geometry::PinholeCamera& camera);

  const std::filesystem::path& scene_dir() const { return scene_dir_; }
  std::filesystem::path processed_dir() const { return scene_dir_ / "processed"; }
  std::filesystem::path images_dir() const { return processed_dir() / "images"; }
  std::filesystem::path masks_dir() const { return processed_dir() / "image_masks"; }
  std::filesystem::path rendered_dir() const { return processed_dir() / "rendered_images"; }
  std::filesystem::path mesh_path() const { return processed_dir() / "fusion_mesh.ply"; }
  /// The simulator's ground truth lives beside `processed/`, never inside it.
  std::filesystem::path ground_truth_dir() const { return scene_dir_ / "ground_truth"; }

  const geometry::PinholeCamera& camera() const { return camera_; }
  const std::vector<FrameRecord>& frames() const { return frames_; }
  std::vector<int> FrameIndices() const;
  /// The record of frame `index`, or NOT_FOUND.
  absl::StatusOr<FrameRecord> Frame(int index) const;
  absl::StatusOr<geometry::RigidTransform> X_WC(int index) const;

  bool HasImages(int index) const;
  bool HasMask(int index) const;
  bool HasRenderedDepth(int index) const;

  absl::StatusOr<cv::Mat> ReadRgb(int index) const;           ///< CV_8UC3 RGB
  absl::StatusOr<cv::Mat> ReadDepthMm(int index) const;       ///< CV_16UC1 mm
  absl::StatusOr<cv::Mat> ReadMask(int index) const;          ///< CV_8UC1
  absl::StatusOr<cv::Mat> ReadRenderedDepthMm(int index) const;  ///< CV_16UC1 mm

  /// Writes the RGB and depth images of a frame and records its pose. The pose file is not
  /// rewritten until Flush() (or the next WriteFrame that passes `flush = true`), so writing
  /// hundreds of frames stays cheap; images are written before their pose is recorded.
  absl::Status WriteFrame(int index, const cv::Mat& rgb, const cv::Mat& depth_mm,
                          const geometry::RigidTransform& X_WC, int64_t timestamp_ns,
                          bool flush = false);
  absl::Status WriteMask(int index, const cv::Mat& mask) const;
  absl::Status WriteRenderedDepthMm(int index, const cv::Mat& depth_mm) const;
  /// Writes pose_data.yaml.
  absl::Status Flush() const;

  /// The labels of the objects in the scene (scene_info.yaml), as given by whoever set the
  /// scene up (a robot operator, or the simulated collection); empty when the file is absent.
  /// INVALID_ARGUMENT naming the file when it exists but is malformed.
  absl::StatusOr<std::vector<std::string>> ReadObjectLabels() const;
  /// Writes scene_info.yaml atomically. INVALID_ARGUMENT for an empty label.
  absl::Status WriteObjectLabels(const std::vector<std::string>& labels) const;
  std::filesystem::path scene_info_path() const { return scene_dir_ / "scene_info.yaml"; }

 private:
  SceneLog(std::filesystem::path scene_dir, geometry::PinholeCamera camera,
           std::vector<FrameRecord> frames);
  absl::StatusOr<cv::Mat> ReadImage(const std::filesystem::path& path, int expected_type,
                                    bool is_colour) const;
  absl::Status CheckImageSize(const cv::Mat& image, const char* what) const;

  std::filesystem::path scene_dir_;
  geometry::PinholeCamera camera_;
  std::vector<FrameRecord> frames_;  // sorted by index
};

/// Writes an image atomically (temp file + rename). `image` is RGB for 3 channels.
absl::Status WriteImage(const std::filesystem::path& path, const cv::Mat& image);

}  // namespace don::scene
