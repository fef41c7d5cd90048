#pragma once
// Conversions between API messages (don.v1) and core types, with input checks that name the
// offending request field.
//
// Conventions crossing here: quaternions are (w, x, y, z) on both sides (core/geometry); images
// in core are RGB-ordered CV_8UC3 and CV_16UC1 millimetres, on the wire row-major without padding,
// uint16 little-endian.

#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/geometry/camera.h"
#include "core/geometry/rigid_transform.h"
#include "google/protobuf/timestamp.pb.h"
#include "opencv2/core.hpp"
#include "proto/don/v1/common.pb.h"

namespace don::server {

/// A pose from the request. INVALID_ARGUMENT naming `field` if it is missing (`pose` null),
/// not finite, or its quaternion is not unit length within 1e-3.
absl::StatusOr<geometry::RigidTransform> PoseFromProto(const v1::Pose* pose,
                                                       const std::string& field);
void PoseToProto(const geometry::RigidTransform& X_AB, v1::Pose* pose);

void CameraToProto(const geometry::PinholeCamera& camera, v1::CameraIntrinsics* intrinsics);

/// CV_8UC3 (RGB) -> RGB8, CV_16UC1 -> DEPTH16_MM, CV_8UC1 -> MONO8. INVALID_ARGUMENT otherwise.
absl::Status ImageToProto(const cv::Mat& image, v1::Image* proto);

/// An uploaded RGB image as CV_8UC3 (RGB order). INVALID_ARGUMENT naming `field` (e.g.
/// "image.image") for another encoding, width or height outside [16, 4096], or data that is not
/// exactly width * height * 3 bytes.
absl::StatusOr<cv::Mat> RgbImageFromProto(const v1::Image& image, const std::string& field);

/// A CV_32FC(D) descriptor image as a Tensor of shape [H, W, D], DTYPE_FLOAT32, little-endian.
void DescriptorsToTensor(const cv::Mat& descriptors, v1::Tensor* tensor);

/// A float32 vector as a Tensor of shape [D], DTYPE_FLOAT32, little-endian.
void FloatVectorToTensor(const std::vector<float>& values, v1::Tensor* tensor);

/// A float32 vector from a Tensor of shape [D] or [1, D]. INVALID_ARGUMENT naming `field` for
/// another dtype or shape, or data of another size than D * 4 bytes.
absl::StatusOr<std::vector<float>> FloatVectorFromTensor(const v1::Tensor& tensor,
                                                         const std::string& field);

void TimestampFromNs(int64_t unix_ns, google::protobuf::Timestamp* timestamp);

}  // namespace don::server
