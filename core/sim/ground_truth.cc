#include "core/sim/ground_truth.h"

#include <cmath>

#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"
#include "core/scene/scene_log.h"
#include "opencv2/imgcodecs.hpp"
#include "opencv2/imgproc.hpp"
#include "yaml-cpp/yaml.h"

namespace don::sim {
namespace fs = std::filesystem;
namespace {

constexpr double kSurfaceOffsetM = 0.32768;
constexpr double kSurfaceStepM = 1e-5;
constexpr double kDepthStepM = 1e-4;

absl::StatusOr<cv::Mat> ReadExact(const fs::path& path, int type) {
  if (!fs::exists(path)) return absl::NotFoundError(absl::StrCat(path.string(), " not found"));
  cv::Mat image = cv::imread(path.string(), cv::IMREAD_UNCHANGED);
  if (image.empty() || image.type() != type) {
    return absl::DataLossError(absl::StrCat("cannot decode ", path.string()));
  }
  return image;
}

}  // namespace

absl::Status WriteGroundTruthFrame(const fs::path& dir, int index, const RenderOutput& render) {
  std::error_code error;
  fs::create_directories(dir, error);
  if (error) return absl::PermissionDeniedError(absl::StrCat("cannot create ", dir.string()));
  const std::string stem = scene::FrameStem(index);
  cv::Mat depth(render.depth_m.size(), CV_16UC1);
  render.depth_m.convertTo(depth, CV_16UC1, 1.0 / kDepthStepM);
  cv::Mat surface(render.surface_O.size(), CV_16UC3, cv::Scalar(0, 0, 0));
  for (int r = 0; r < surface.rows; ++r) {
    const cv::Vec3f* in = render.surface_O.ptr<cv::Vec3f>(r);
    const uint16_t* id = render.instance.ptr<uint16_t>(r);
    cv::Vec3w* out = surface.ptr<cv::Vec3w>(r);
    for (int c = 0; c < surface.cols; ++c) {
      if (id[c] == 0 || !std::isfinite(in[c][0])) continue;
      for (int k = 0; k < 3; ++k) {
        out[c][k] = cv::saturate_cast<uint16_t>((in[c][k] + kSurfaceOffsetM) / kSurfaceStepM);
      }
    }
  }
  // WriteImage treats 3-channel images as RGB and swaps them to OpenCV's BGR before imwrite;
  // pre-swap so that imread returns the channels as (x, y, z).
  cv::Mat surface_bgr;
  cv::cvtColor(surface, surface_bgr, cv::COLOR_RGB2BGR);
  DON_RETURN_IF_ERROR(scene::WriteImage(dir / (stem + "_instance.png"), render.instance));
  DON_RETURN_IF_ERROR(scene::WriteImage(dir / (stem + "_depth_100um.png"), depth));
  DON_RETURN_IF_ERROR(scene::WriteImage(dir / (stem + "_surface_O.png"), surface_bgr));
  return absl::OkStatus();
}

absl::StatusOr<GroundTruthFrame> ReadGroundTruthFrame(const fs::path& dir, int index) {
  const std::string stem = scene::FrameStem(index);
  GroundTruthFrame frame;
  DON_ASSIGN_OR_RETURN(frame.instance, ReadExact(dir / (stem + "_instance.png"), CV_16UC1));
  DON_ASSIGN_OR_RETURN(cv::Mat depth, ReadExact(dir / (stem + "_depth_100um.png"), CV_16UC1));
  depth.convertTo(frame.depth_m, CV_32FC1, kDepthStepM);
  DON_ASSIGN_OR_RETURN(cv::Mat surface, ReadExact(dir / (stem + "_surface_O.png"), CV_16UC3));
  frame.surface_O.create(surface.size(), CV_32FC3);
  const float nan = std::numeric_limits<float>::quiet_NaN();
  for (int r = 0; r < surface.rows; ++r) {
    const cv::Vec3w* in = surface.ptr<cv::Vec3w>(r);
    const uint16_t* id = frame.instance.ptr<uint16_t>(r);
    cv::Vec3f* out = frame.surface_O.ptr<cv::Vec3f>(r);
    for (int c = 0; c < surface.cols; ++c) {
      if (id[c] == 0) {
        out[c] = cv::Vec3f(nan, nan, nan);
        continue;
      }
      for (int k = 0; k < 3; ++k) {
        out[c][k] = static_cast<float>(in[c][k] * kSurfaceStepM - kSurfaceOffsetM);
      }
    }
  }
  return frame;
}

absl::StatusOr<std::vector<WorldObjectRecord>> ReadWorldObjects(const fs::path& world_yaml) {
  if (!fs::exists(world_yaml)) {
    return absl::NotFoundError(absl::StrCat(world_yaml.string(), " not found"));
  }
  std::vector<WorldObjectRecord> objects;
  try {
    const YAML::Node root = YAML::LoadFile(world_yaml.string());
    for (const auto& object : root["objects"]) {
      WorldObjectRecord record;
      record.instance_id = object["instance_id"].as<int>();
      record.name = object["name"].as<std::string>();
      record.category = object["category"] ? object["category"].as<std::string>() : "";
      const YAML::Node q = object["X_WO"]["quaternion"];
      const YAML::Node t = object["X_WO"]["translation"];
      record.X_WO = geometry::FromQuaternionTranslation(
          {q["w"].as<double>(), q["x"].as<double>(), q["y"].as<double>(), q["z"].as<double>()},
          Eigen::Vector3d(t["x"].as<double>(), t["y"].as<double>(), t["z"].as<double>()));
      const YAML::Node d = object["deformation"];
      if (d) {
        record.deformation.squash = d["squash"].as<double>();
        record.deformation.twist_rad = d["twist_rad"].as<double>();
        record.deformation.bend_curvature_per_m = d["bend_curvature_per_m"].as<double>();
      }
      objects.push_back(std::move(record));
    }
  } catch (const YAML::Exception& e) {
    return absl::InvalidArgumentError(absl::StrCat(world_yaml.string(), ": ", e.what()));
  }
  return objects;
}

}  // namespace don::sim
