#include "core/scene/scene_log.h"

#include <algorithm>
#include <fstream>
#include <system_error>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/common/status_macros.h"
#include "opencv2/imgcodecs.hpp"
#include "opencv2/imgproc.hpp"
#include "yaml-cpp/yaml.h"

namespace don::scene {
namespace fs = std::filesystem;

namespace {

absl::Status WriteTextAtomically(const fs::path& path, const std::string& text) {
  const fs::path temp = path.string() + ".tmp";
  {
    std::ofstream out(temp, std::ios::binary | std::ios::trunc);
    if (!out) return absl::PermissionDeniedError(absl::StrCat("cannot write ", temp.string()));
    out << text;
    out.flush();
    if (!out) return absl::DataLossError(absl::StrCat("failed writing ", temp.string()));
  }
  std::error_code error;
  fs::rename(temp, path, error);
  if (error) {
    return absl::PermissionDeniedError(
        absl::StrCat("cannot rename ", temp.string(), " to ", path.string(), ": ",
                     error.message()));
  }
  return absl::OkStatus();
}

absl::StatusOr<YAML::Node> LoadYaml(const fs::path& path) {
  if (!fs::exists(path)) return absl::NotFoundError(absl::StrCat(path.string(), " not found"));
  try {
    return YAML::LoadFile(path.string());
  } catch (const YAML::Exception& e) {
    return absl::InvalidArgumentError(
        absl::StrCat("cannot parse ", path.string(), ": ", e.what()));
  }
}

std::vector<double> ReadDoubles(const YAML::Node& node) {
  std::vector<double> values;
  if (!node || !node.IsSequence()) return values;
  for (const auto& item : node) values.push_back(item.as<double>());
  return values;
}

}  // namespace

std::string FrameStem(int index) { return absl::StrFormat("%06d", index); }

absl::StatusOr<geometry::PinholeCamera> ReadCameraInfo(const fs::path& path) {
  DON_ASSIGN_OR_RETURN(YAML::Node root, LoadYaml(path));
  try {
    geometry::PinholeCamera::Options o;
    const std::vector<double> K = ReadDoubles(root["camera_matrix"]["data"]);
    if (K.size() != 9) {
      return absl::InvalidArgumentError(absl::StrCat(
          path.string(), ": camera_matrix.data must have 9 values, has ", K.size()));
    }
    o.fx = K[0];
    o.cx = K[2];
    o.fy = K[4];
    o.cy = K[5];
    if (!root["image_width"] || !root["image_height"]) {
      return absl::InvalidArgumentError(
          absl::StrCat(path.string(), ": image_width / image_height missing"));
    }
    o.width = root["image_width"].as<int>();
    o.height = root["image_height"].as<int>();
    const std::vector<double> d = ReadDoubles(root["distortion_coefficients"]["data"]);
    if (!d.empty()) {
      if (d.size() < 4) {
        return absl::InvalidArgumentError(absl::StrCat(
            path.string(), ": distortion_coefficients.data needs 4 or 5 values, has ",
            d.size()));
      }
      o.distortion = {d[0], d[1], d[2], d[3], d.size() > 4 ? d[4] : 0.0};
    }
    auto camera = geometry::PinholeCamera::Create(o);
    if (!camera.ok()) {
      return absl::InvalidArgumentError(
          absl::StrCat(path.string(), ": ", camera.status().message()));
    }
    return camera;
  } catch (const YAML::Exception& e) {
    return absl::InvalidArgumentError(absl::StrCat(path.string(), ": ", e.what()));
  }
}

absl::Status WriteCameraInfo(const geometry::PinholeCamera& camera, const fs::path& path) {
  YAML::Emitter out;
  out << YAML::BeginMap;
  auto matrix = [&](const char* key, int rows, int cols, const std::vector<double>& data) {
    out << YAML::Key << key << YAML::Value << YAML::BeginMap;
    out << YAML::Key << "cols" << YAML::Value << cols;
    out << YAML::Key << "data" << YAML::Value << YAML::BeginSeq;
    for (double value : data) out << value;
    out << YAML::EndSeq;
    out << YAML::Key << "rows" << YAML::Value << rows;
    out << YAML::EndMap;
  };
  out.SetDoublePrecision(17);
  const auto d = camera.distortion().AsArray();
  matrix("camera_matrix", 3, 3,
         {camera.fx(), 0, camera.cx(), 0, camera.fy(), camera.cy(), 0, 0, 1});
  matrix("distortion_coefficients", 1, 5, {d.begin(), d.end()});
  out << YAML::Key << "distortion_model" << YAML::Value << "plumb_bob";
  out << YAML::Key << "image_height" << YAML::Value << camera.height();
  out << YAML::Key << "image_width" << YAML::Value << camera.width();
  matrix("projection_matrix", 3, 4,
         {camera.fx(), 0, camera.cx(), 0, 0, camera.fy(), camera.cy(), 0, 0, 0, 1, 0});
  matrix("rectification_matrix", 3, 3, {1, 0, 0, 0, 1, 0, 0, 0, 1});
  out << YAML::EndMap;
  return WriteTextAtomically(path, std::string(out.c_str()) + "\n");
}

absl::StatusOr<std::vector<FrameRecord>> ReadPoseData(const fs::path& path) {
  DON_ASSIGN_OR_RETURN(YAML::Node root, LoadYaml(path));
  std::vector<FrameRecord> records;
  if (root.IsNull()) return records;  // an empty scene
  if (!root.IsMap()) {
    return absl::InvalidArgumentError(absl::StrCat(path.string(), ": expected a map of frames"));
  }
  try {
    for (const auto& entry : root) {
      FrameRecord record;
      record.index = entry.first.as<int>();
      const YAML::Node& frame = entry.second;
      const YAML::Node& c2w = frame["camera_to_world"];
      if (!c2w || !c2w["quaternion"] || !c2w["translation"]) {
        return absl::InvalidArgumentError(absl::StrCat(
            path.string(), ": frame ", record.index, " has no camera_to_world pose"));
      }
      const YAML::Node& q = c2w["quaternion"];
      const YAML::Node& t = c2w["translation"];
      const std::array<double, 4> wxyz = {q["w"].as<double>(), q["x"].as<double>(),
                                          q["y"].as<double>(), q["z"].as<double>()};
      const double norm = std::sqrt(wxyz[0] * wxyz[0] + wxyz[1] * wxyz[1] +
                                    wxyz[2] * wxyz[2] + wxyz[3] * wxyz[3]);
      if (!(norm > 0.5 && norm < 1.5)) {
        return absl::InvalidArgumentError(absl::StrFormat(
            "%s: frame %d quaternion has norm %g, expected 1", path.string(), record.index,
            norm));
      }
      record.X_WC = geometry::FromQuaternionTranslation(
          wxyz, {t["x"].as<double>(), t["y"].as<double>(), t["z"].as<double>()});
      const std::string stem = FrameStem(record.index);
      record.rgb_filename = frame["rgb_image_filename"]
                                ? frame["rgb_image_filename"].as<std::string>()
                                : stem + "_rgb.png";
      record.depth_filename = frame["depth_image_filename"]
                                  ? frame["depth_image_filename"].as<std::string>()
                                  : stem + "_depth.png";
      record.timestamp_ns = frame["timestamp"] ? frame["timestamp"].as<int64_t>() : 0;
      records.push_back(record);
    }
  } catch (const YAML::Exception& e) {
    return absl::InvalidArgumentError(absl::StrCat(path.string(), ": ", e.what()));
  }
  std::sort(records.begin(), records.end(),
            [](const FrameRecord& a, const FrameRecord& b) { return a.index < b.index; });
  return records;
}

absl::Status WritePoseData(const std::vector<FrameRecord>& records, const fs::path& path) {
  YAML::Emitter out;
  out.SetDoublePrecision(17);
  out << YAML::BeginMap;
  for (const FrameRecord& record : records) {
    const auto q = geometry::QuaternionWxyz(record.X_WC);
    const Eigen::Vector3d t = record.X_WC.translation();
    out << YAML::Key << record.index << YAML::Value << YAML::BeginMap;
    out << YAML::Key << "camera_to_world" << YAML::Value << YAML::BeginMap;
    out << YAML::Key << "quaternion" << YAML::Value << YAML::BeginMap << YAML::Key << "w"
        << YAML::Value << q[0] << YAML::Key << "x" << YAML::Value << q[1] << YAML::Key << "y"
        << YAML::Value << q[2] << YAML::Key << "z" << YAML::Value << q[3] << YAML::EndMap;
    out << YAML::Key << "translation" << YAML::Value << YAML::BeginMap << YAML::Key << "x"
        << YAML::Value << t.x() << YAML::Key << "y" << YAML::Value << t.y() << YAML::Key << "z"
        << YAML::Value << t.z() << YAML::EndMap;
    out << YAML::EndMap;
    out << YAML::Key << "depth_image_filename" << YAML::Value << record.depth_filename;
    out << YAML::Key << "rgb_image_filename" << YAML::Value << record.rgb_filename;
    out << YAML::Key << "timestamp" << YAML::Value << record.timestamp_ns;
    out << YAML::EndMap;
  }
  out << YAML::EndMap;
  return WriteTextAtomically(path, std::string(out.c_str()) + "\n");
}

absl::Status WriteImage(const fs::path& path, const cv::Mat& image) {
  cv::Mat to_write;  // never convert in place: the caller's image stays RGB
  if (image.channels() == 3) {
    cv::cvtColor(image, to_write, cv::COLOR_RGB2BGR);
  } else {
    to_write = image;
  }
  const fs::path temp = path.parent_path() / (path.stem().string() + ".tmp.png");
  try {
    if (!cv::imwrite(temp.string(), to_write)) {
      return absl::PermissionDeniedError(absl::StrCat("cannot write image ", temp.string()));
    }
  } catch (const cv::Exception& e) {
    return absl::InvalidArgumentError(
        absl::StrCat("cannot write image ", path.string(), ": ", e.what()));
  }
  std::error_code error;
  fs::rename(temp, path, error);
  if (error) {
    return absl::PermissionDeniedError(
        absl::StrCat("cannot rename to ", path.string(), ": ", error.message()));
  }
  return absl::OkStatus();
}

SceneLog::SceneLog(fs::path scene_dir, geometry::PinholeCamera camera,
                   std::vector<FrameRecord> frames)
    : scene_dir_(std::move(scene_dir)), camera_(std::move(camera)), frames_(std::move(frames)) {}

absl::StatusOr<SceneLog> SceneLog::Open(const fs::path& scene_dir) {
  const fs::path images = scene_dir / "processed" / "images";
  if (!fs::is_directory(images)) {
    return absl::NotFoundError(absl::StrCat(
        "not a scene folder: ", images.string(), " does not exist"));
  }
  DON_ASSIGN_OR_RETURN(geometry::PinholeCamera camera,
                       ReadCameraInfo(images / "camera_info.yaml"));
  std::vector<FrameRecord> frames;
  if (fs::exists(images / "pose_data.yaml")) {
    DON_ASSIGN_OR_RETURN(frames, ReadPoseData(images / "pose_data.yaml"));
  }
  return SceneLog(scene_dir, std::move(camera), std::move(frames));
}

absl::StatusOr<SceneLog> SceneLog::Create(const fs::path& scene_dir,
                                          const geometry::PinholeCamera& camera) {
  std::error_code error;
  SceneLog log(scene_dir, camera, {});
  for (const fs::path& dir : {log.images_dir(), log.masks_dir(), log.rendered_dir()}) {
    fs::create_directories(dir, error);
    if (error || !fs::is_directory(dir)) {
      return absl::PermissionDeniedError(absl::StrCat(
          "cannot create scene folder ", dir.string(), ": ",
          error ? error.message() : "not a directory"));
    }
  }
  if (fs::exists(log.images_dir() / "pose_data.yaml")) {
    auto existing = ReadPoseData(log.images_dir() / "pose_data.yaml");
    if (!existing.ok() || !existing->empty()) {
      return absl::AlreadyExistsError(
          absl::StrCat("scene ", scene_dir.string(), " already has frames"));
    }
  }
  DON_RETURN_IF_ERROR(WriteCameraInfo(camera, log.images_dir() / "camera_info.yaml"));
  DON_RETURN_IF_ERROR(log.Flush());
  return log;
}

std::vector<int> SceneLog::FrameIndices() const {
  std::vector<int> indices;
  indices.reserve(frames_.size());
  for (const FrameRecord& record : frames_) indices.push_back(record.index);
  return indices;
}

absl::StatusOr<FrameRecord> SceneLog::Frame(int index) const {
  auto it = std::lower_bound(frames_.begin(), frames_.end(), index,
                             [](const FrameRecord& r, int i) { return r.index < i; });
  if (it == frames_.end() || it->index != index) {
    return absl::NotFoundError(
        absl::StrCat("scene ", scene_dir_.string(), " has no frame ", index));
  }
  return *it;
}

absl::StatusOr<geometry::RigidTransform> SceneLog::X_WC(int index) const {
  DON_ASSIGN_OR_RETURN(FrameRecord record, Frame(index));
  return record.X_WC;
}

bool SceneLog::HasImages(int index) const {
  auto record = Frame(index);
  return record.ok() && fs::exists(images_dir() / record->rgb_filename) &&
         fs::exists(images_dir() / record->depth_filename);
}

bool SceneLog::HasMask(int index) const {
  return fs::exists(masks_dir() / (FrameStem(index) + "_mask.png"));
}

bool SceneLog::HasRenderedDepth(int index) const {
  return fs::exists(rendered_dir() / (FrameStem(index) + "_depth.png"));
}

absl::StatusOr<cv::Mat> SceneLog::ReadImage(const fs::path& path, int expected_type,
                                            bool is_colour) const {
  if (!fs::exists(path)) return absl::NotFoundError(absl::StrCat(path.string(), " not found"));
  cv::Mat image;
  try {
    image = cv::imread(path.string(), is_colour ? cv::IMREAD_COLOR : cv::IMREAD_UNCHANGED);
  } catch (const cv::Exception& e) {
    return absl::DataLossError(absl::StrCat("cannot read ", path.string(), ": ", e.what()));
  }
  if (image.empty()) return absl::DataLossError(absl::StrCat("cannot decode ", path.string()));
  if (is_colour) cv::cvtColor(image, image, cv::COLOR_BGR2RGB);
  if (image.channels() == 3 && !is_colour) cv::cvtColor(image, image, cv::COLOR_BGR2GRAY);
  if (image.type() != expected_type) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "%s has pixel type %d, expected %d (%s)", path.string(), image.type(), expected_type,
        expected_type == CV_16UC1 ? "16-bit depth in mm" : "8-bit"));
  }
  if (image.cols != camera_.width() || image.rows != camera_.height()) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "%s is %dx%d but camera_info.yaml says %dx%d", path.string(), image.cols, image.rows,
        camera_.width(), camera_.height()));
  }
  return image;
}

absl::StatusOr<cv::Mat> SceneLog::ReadRgb(int index) const {
  DON_ASSIGN_OR_RETURN(FrameRecord record, Frame(index));
  return ReadImage(images_dir() / record.rgb_filename, CV_8UC3, true);
}

absl::StatusOr<cv::Mat> SceneLog::ReadDepthMm(int index) const {
  DON_ASSIGN_OR_RETURN(FrameRecord record, Frame(index));
  return ReadImage(images_dir() / record.depth_filename, CV_16UC1, false);
}

absl::StatusOr<cv::Mat> SceneLog::ReadMask(int index) const {
  return ReadImage(masks_dir() / (FrameStem(index) + "_mask.png"), CV_8UC1, false);
}

absl::StatusOr<cv::Mat> SceneLog::ReadRenderedDepthMm(int index) const {
  return ReadImage(rendered_dir() / (FrameStem(index) + "_depth.png"), CV_16UC1, false);
}

absl::Status SceneLog::CheckImageSize(const cv::Mat& image, const char* what) const {
  if (image.cols != camera_.width() || image.rows != camera_.height()) {
    return absl::InvalidArgumentError(absl::StrFormat("%s image is %dx%d, the camera is %dx%d",
                                                      what, image.cols, image.rows,
                                                      camera_.width(), camera_.height()));
  }
  return absl::OkStatus();
}

absl::Status SceneLog::WriteFrame(int index, const cv::Mat& rgb, const cv::Mat& depth_mm,
                                  const geometry::RigidTransform& X_WC, int64_t timestamp_ns,
                                  bool flush) {
  if (index < 0) return absl::InvalidArgumentError(absl::StrCat("frame index ", index, " < 0"));
  if (rgb.type() != CV_8UC3) return absl::InvalidArgumentError("rgb image must be CV_8UC3");
  if (depth_mm.type() != CV_16UC1) {
    return absl::InvalidArgumentError("depth image must be CV_16UC1 in millimetres");
  }
  DON_RETURN_IF_ERROR(CheckImageSize(rgb, "rgb"));
  DON_RETURN_IF_ERROR(CheckImageSize(depth_mm, "depth"));
  FrameRecord record;
  record.index = index;
  record.X_WC = X_WC;
  record.rgb_filename = FrameStem(index) + "_rgb.png";
  record.depth_filename = FrameStem(index) + "_depth.png";
  record.timestamp_ns = timestamp_ns;
  DON_RETURN_IF_ERROR(WriteImage(images_dir() / record.rgb_filename, rgb));
  DON_RETURN_IF_ERROR(WriteImage(images_dir() / record.depth_filename, depth_mm));
  auto it = std::lower_bound(frames_.begin(), frames_.end(), index,
                             [](const FrameRecord& r, int i) { return r.index < i; });
  if (it != frames_.end() && it->index == index) {
    *it = record;
  } else {
    frames_.insert(it, record);
  }
  if (flush) return Flush();
  return absl::OkStatus();
}

absl::Status SceneLog::WriteMask(int index, const cv::Mat& mask) const {
  if (mask.type() != CV_8UC1) return absl::InvalidArgumentError("mask must be CV_8UC1");
  DON_RETURN_IF_ERROR(CheckImageSize(mask, "mask"));
  std::error_code error;
  fs::create_directories(masks_dir(), error);  // a scene imported without the folder
  return WriteImage(masks_dir() / (FrameStem(index) + "_mask.png"), mask);
}

absl::Status SceneLog::WriteRenderedDepthMm(int index, const cv::Mat& depth_mm) const {
  if (depth_mm.type() != CV_16UC1) {
    return absl::InvalidArgumentError("rendered depth must be CV_16UC1 in millimetres");
  }
  DON_RETURN_IF_ERROR(CheckImageSize(depth_mm, "rendered depth"));
  std::error_code error;
  fs::create_directories(rendered_dir(), error);
  return WriteImage(rendered_dir() / (FrameStem(index) + "_depth.png"), depth_mm);
}

absl::Status SceneLog::Flush() const {
  return WritePoseData(frames_, images_dir() / "pose_data.yaml");
}

absl::StatusOr<std::vector<std::string>> SceneLog::ReadObjectLabels() const {
  std::vector<std::string> labels;
  if (!fs::exists(scene_info_path())) return labels;
  DON_ASSIGN_OR_RETURN(YAML::Node root, LoadYaml(scene_info_path()));
  const YAML::Node node = root.IsMap() ? root["object_labels"] : YAML::Node();
  if (!node || !node.IsSequence()) {
    return absl::InvalidArgumentError(absl::StrCat(
        scene_info_path().string(), " has no 'object_labels' list (expected object_labels: [name, ...])"));
  }
  try {
    for (const YAML::Node& label : node) labels.push_back(label.as<std::string>());
  } catch (const YAML::Exception& e) {
    return absl::InvalidArgumentError(
        absl::StrCat(scene_info_path().string(), ": object_labels: ", e.what()));
  }
  for (const std::string& label : labels) {
    if (label.empty()) {
      return absl::InvalidArgumentError(
          absl::StrCat(scene_info_path().string(), " has an empty object label"));
    }
  }
  return labels;
}

absl::Status SceneLog::WriteObjectLabels(const std::vector<std::string>& labels) const {
  YAML::Emitter out;
  out << YAML::BeginMap << YAML::Key << "object_labels" << YAML::Value << YAML::Flow
      << YAML::BeginSeq;
  for (const std::string& label : labels) {
    if (label.empty()) return absl::InvalidArgumentError("an object label is empty");
    out << label;
  }
  out << YAML::EndSeq << YAML::EndMap;
  return WriteTextAtomically(scene_info_path(), std::string(out.c_str()) + "\n");
}

}  // namespace don::scene
