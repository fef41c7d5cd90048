#include "server/proto_convert.h"

#include <cmath>
#include <cstring>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/common/status_macros.h"

namespace don::server {

absl::StatusOr<geometry::RigidTransform> PoseFromProto(const v1::Pose* pose,
                                                       const std::string& field) {
  if (pose == nullptr) return absl::InvalidArgumentError(absl::StrCat(field, " is required"));
  if (!pose->has_rotation()) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, ".rotation is required (unit quaternion w, x, y, z)"));
  }
  const v1::Quaternion& q = pose->rotation();
  const v1::Vector3& t = pose->translation_m();
  for (double value : {q.w(), q.x(), q.y(), q.z()}) {
    if (!std::isfinite(value)) {
      return absl::InvalidArgumentError(absl::StrCat(field, ".rotation has a non-finite value"));
    }
  }
  for (double value : {t.x(), t.y(), t.z()}) {
    if (!std::isfinite(value)) {
      return absl::InvalidArgumentError(
          absl::StrCat(field, ".translation_m has a non-finite value"));
    }
  }
  const double norm = std::sqrt(q.w() * q.w() + q.x() * q.x() + q.y() * q.y() + q.z() * q.z());
  if (std::abs(norm - 1.0) > 1e-3) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "%s.rotation: quaternion (w=%g, x=%g, y=%g, z=%g) has norm %g; it must be unit length "
        "(within 1e-3)",
        field, q.w(), q.x(), q.y(), q.z(), norm));
  }
  return geometry::FromQuaternionTranslation({q.w(), q.x(), q.y(), q.z()},
                                             Eigen::Vector3d(t.x(), t.y(), t.z()));
}

void PoseToProto(const geometry::RigidTransform& X_AB, v1::Pose* pose) {
  const std::array<double, 4> q = geometry::QuaternionWxyz(X_AB);
  pose->mutable_rotation()->set_w(q[0]);
  pose->mutable_rotation()->set_x(q[1]);
  pose->mutable_rotation()->set_y(q[2]);
  pose->mutable_rotation()->set_z(q[3]);
  const Eigen::Vector3d& p = X_AB.translation();
  pose->mutable_translation_m()->set_x(p.x());
  pose->mutable_translation_m()->set_y(p.y());
  pose->mutable_translation_m()->set_z(p.z());
}

void CameraToProto(const geometry::PinholeCamera& camera, v1::CameraIntrinsics* intrinsics) {
  intrinsics->set_width(camera.width());
  intrinsics->set_height(camera.height());
  intrinsics->set_fx(camera.fx());
  intrinsics->set_fy(camera.fy());
  intrinsics->set_cx(camera.cx());
  intrinsics->set_cy(camera.cy());
  intrinsics->clear_distortion();
  for (double k : camera.distortion().AsArray()) intrinsics->add_distortion(k);
}

absl::Status ImageToProto(const cv::Mat& image, v1::Image* proto) {
  // The wire format is little-endian; so is every platform this builds for (checked here).
  static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__, "uint16 images assume little-endian");
  v1::Image::Encoding encoding;
  switch (image.type()) {
    case CV_8UC3:
      encoding = v1::Image::ENCODING_RGB8;
      break;
    case CV_16UC1:
      encoding = v1::Image::ENCODING_DEPTH16_MM;
      break;
    case CV_8UC1:
      encoding = v1::Image::ENCODING_MONO8;
      break;
    default:
      return absl::InvalidArgumentError(
          absl::StrFormat("image type %d has no wire encoding", image.type()));
  }
  proto->set_width(image.cols);
  proto->set_height(image.rows);
  proto->set_encoding(encoding);
  const size_t row_bytes = image.cols * image.elemSize();
  std::string* data = proto->mutable_data();
  data->resize(row_bytes * image.rows);
  for (int r = 0; r < image.rows; ++r) {
    std::memcpy(data->data() + r * row_bytes, image.ptr(r), row_bytes);
  }
  return absl::OkStatus();
}

absl::StatusOr<cv::Mat> RgbImageFromProto(const v1::Image& image, const std::string& field) {
  if (image.encoding() != v1::Image::ENCODING_RGB8) {
    return absl::InvalidArgumentError(
        absl::StrFormat("%s.encoding is %s; an RGB image (ENCODING_RGB8) is required", field,
                        v1::Image::Encoding_Name(image.encoding())));
  }
  constexpr int kMinSide = 16, kMaxSide = 4096;
  if (image.width() < kMinSide || image.width() > kMaxSide || image.height() < kMinSide ||
      image.height() > kMaxSide) {
    return absl::InvalidArgumentError(
        absl::StrFormat("%s: size %dx%d; width and height must be in [%d, %d]", field,
                        image.width(), image.height(), kMinSide, kMaxSide));
  }
  const size_t expected = static_cast<size_t>(image.width()) * image.height() * 3;
  if (image.data().size() != expected) {
    return absl::InvalidArgumentError(
        absl::StrFormat("%s.data has %d bytes; a %dx%d RGB8 image has %d", field,
                        image.data().size(), image.width(), image.height(), expected));
  }
  cv::Mat rgb(image.height(), image.width(), CV_8UC3);
  std::memcpy(rgb.data, image.data().data(), expected);
  return rgb;
}

void DescriptorsToTensor(const cv::Mat& descriptors, v1::Tensor* tensor) {
  static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__, "float tensors assume little-endian");
  DON_CHECK(descriptors.depth() == CV_32F);
  tensor->Clear();
  tensor->add_shape(descriptors.rows);
  tensor->add_shape(descriptors.cols);
  tensor->add_shape(descriptors.channels());
  tensor->set_dtype(v1::DTYPE_FLOAT32);
  const size_t row_bytes = descriptors.cols * descriptors.elemSize();
  std::string* data = tensor->mutable_data();
  data->resize(row_bytes * descriptors.rows);
  for (int r = 0; r < descriptors.rows; ++r) {
    std::memcpy(data->data() + r * row_bytes, descriptors.ptr(r), row_bytes);
  }
}

void FloatVectorToTensor(const std::vector<float>& values, v1::Tensor* tensor) {
  static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__, "float tensors assume little-endian");
  tensor->Clear();
  tensor->add_shape(static_cast<int64_t>(values.size()));
  tensor->set_dtype(v1::DTYPE_FLOAT32);
  tensor->set_data(reinterpret_cast<const char*>(values.data()), values.size() * sizeof(float));
}

absl::StatusOr<std::vector<float>> FloatVectorFromTensor(const v1::Tensor& tensor,
                                                         const std::string& field) {
  if (tensor.dtype() != v1::DTYPE_FLOAT32) {
    return absl::InvalidArgumentError(absl::StrFormat("%s.dtype is %s; DTYPE_FLOAT32 is required",
                                                      field, v1::DType_Name(tensor.dtype())));
  }
  const bool vector_shape =
      tensor.shape_size() == 1 || (tensor.shape_size() == 2 && tensor.shape(0) == 1);
  const int64_t count = vector_shape ? tensor.shape(tensor.shape_size() - 1) : -1;
  if (!vector_shape || count < 1 || count > 4096) {
    return absl::InvalidArgumentError(
        absl::StrFormat("%s.shape must be [D] or [1, D] with D in [1, 4096] (%d dimensions given)",
                        field, tensor.shape_size()));
  }
  if (tensor.data().size() != static_cast<size_t>(count) * sizeof(float)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("%s.data has %d bytes; shape [%d] float32 needs %d", field,
                        tensor.data().size(), count, count * sizeof(float)));
  }
  std::vector<float> values(count);
  std::memcpy(values.data(), tensor.data().data(), tensor.data().size());
  return values;
}

void TimestampFromNs(int64_t unix_ns, google::protobuf::Timestamp* timestamp) {
  timestamp->set_seconds(unix_ns / 1'000'000'000);
  timestamp->set_nanos(static_cast<int32_t>(unix_ns % 1'000'000'000));
}

}  // namespace don::server
