#include "core/fusion/scene_processor.h"

#include <chrono>
#include <cmath>
#include <fstream>
#include <optional>
#include <sstream>
#include <system_error>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/common/status_macros.h"
#include "core/fusion/mesh_depth_renderer.h"
#include "core/scene/ply_io.h"
#include "core/scene/scene_log.h"
#include "opencv2/imgcodecs.hpp"
#include "opencv2/imgproc.hpp"

namespace don::fusion {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

double SecondsSince(Clock::time_point start) {
  return std::chrono::duration<double>(Clock::now() - start).count();
}

// Modification time, or nullopt when the file is missing.
std::optional<fs::file_time_type> ModifiedTime(const fs::path& path) {
  std::error_code error;
  const auto time = fs::last_write_time(path, error);
  if (error) return std::nullopt;
  return time;
}

bool NewerThan(const fs::path& output, const fs::path& input) {
  const auto out = ModifiedTime(output), in = ModifiedTime(input);
  return out && in && *out >= *in;
}

fs::path SummaryPath(const scene::SceneLog& log) {
  return log.processed_dir() / "change_detection.yaml";
}
fs::path InstanceMaskPath(const scene::SceneLog& log, int index) {
  return log.masks_dir() / (scene::FrameStem(index) + "_instance_mask.png");
}

absl::Status WriteSummary(const scene::SceneLog& log, const Workspace& workspace,
                          const ChangeDetectionResult& detection) {
  std::ostringstream out;
  out.precision(9);
  out << "# change detection on fusion_mesh.ply (written by don process)\n";
  out << "workspace: {centre_W: [" << workspace.centre_W.x() << ", " << workspace.centre_W.y()
      << ", " << workspace.centre_W.z() << "], radius_m: " << workspace.radius_m
      << ", source: " << (workspace.centre_estimated ? "gaze_point" : "given") << "}\n";
  out << "table_plane: {normal_W: [" << detection.table_normal_W.x() << ", "
      << detection.table_normal_W.y() << ", " << detection.table_normal_W.z()
      << "], offset: " << detection.table_offset << ", inliers: " << detection.table_inliers
      << ", rms_m: " << detection.table_rms_m << "}\n";
  out << "num_objects: " << detection.objects.size() << "\n";
  out << "objects:\n";
  for (const DetectedObject& object : detection.objects) {
    out << "  - {id: " << object.id << ", vertices: " << object.num_vertices << ", centroid_W: ["
        << object.centroid_W.x() << ", " << object.centroid_W.y() << ", "
        << object.centroid_W.z() << "], height_m: " << object.height_m << "}\n";
  }
  const fs::path path = SummaryPath(log);
  const fs::path temp = path.string() + ".tmp";
  {
    std::ofstream file(temp);
    file << out.str();
    if (!file) return absl::InternalError(absl::StrCat("cannot write ", temp.string()));
  }
  std::error_code error;
  fs::rename(temp, path, error);
  if (error) {
    return absl::InternalError(absl::StrCat("cannot rename ", temp.string(), ": ", error.message()));
  }
  return absl::OkStatus();
}

// Reads num_objects back from change_detection.yaml; -1 when missing or unreadable.
int ReadSummaryObjects(const scene::SceneLog& log) {
  std::ifstream file(SummaryPath(log));
  std::string line;
  while (std::getline(file, line)) {
    if (line.rfind("num_objects:", 0) == 0) return std::atoi(line.c_str() + 12);
  }
  return -1;
}

cv::Mat DepthColourMap(const cv::Mat& depth_mm) {
  cv::Mat depth8, coloured;
  depth_mm.convertTo(depth8, CV_8U, 255.0 / 900.0, -300.0 * 255.0 / 900.0);
  cv::applyColorMap(depth8, coloured, cv::COLORMAP_TURBO);
  cv::cvtColor(coloured, coloured, cv::COLOR_BGR2RGB);
  coloured.setTo(cv::Scalar(0, 0, 0), depth_mm == 0);
  return coloured;
}

// Overview: per row one frame: RGB with the instance overlay | raw depth | rendered depth.
absl::Status WriteOverview(const scene::SceneLog& log, const std::vector<int>& indices,
                           int rows_wanted, const fs::path& path) {
  const int rows = std::min<int>(rows_wanted, indices.size());
  if (rows <= 0) return absl::OkStatus();
  const int tile_w = 320, tile_h = 240;
  cv::Mat sheet(rows * tile_h, 3 * tile_w, CV_8UC3, cv::Scalar(0, 0, 0));
  static const cv::Vec3b kColours[] = {{255, 40, 40}, {40, 200, 40},  {60, 90, 255},
                                       {255, 200, 0}, {255, 0, 255},  {0, 220, 220}};
  for (int r = 0; r < rows; ++r) {
    const int index = indices[(indices.size() - 1) * r / std::max(1, rows - 1)];
    DON_ASSIGN_OR_RETURN(cv::Mat rgb, log.ReadRgb(index));
    DON_ASSIGN_OR_RETURN(cv::Mat depth, log.ReadDepthMm(index));
    DON_ASSIGN_OR_RETURN(cv::Mat rendered, log.ReadRenderedDepthMm(index));
    DON_ASSIGN_OR_RETURN(cv::Mat mask, log.ReadMask(index));
    cv::Mat instance = mask;
    if (fs::exists(InstanceMaskPath(log, index))) {
      instance = cv::imread(InstanceMaskPath(log, index).string(), cv::IMREAD_UNCHANGED);
      if (instance.empty() || instance.size() != mask.size()) instance = mask;
    }
    cv::Mat overlay = rgb.clone();
    for (int v = 0; v < overlay.rows; ++v) {
      for (int u = 0; u < overlay.cols; ++u) {
        const int id = instance.at<uint8_t>(v, u);
        if (id > 0) overlay.at<cv::Vec3b>(v, u) = kColours[(id - 1) % 6];
      }
    }
    cv::addWeighted(rgb, 0.45, overlay, 0.55, 0, overlay);
    // Mask outline for a crisp edge.
    std::vector<std::vector<cv::Point>> contours;
    cv::findContours(mask > 0, contours, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_SIMPLE);
    cv::drawContours(overlay, contours, -1, cv::Scalar(255, 255, 255), 1);
    const cv::Mat tiles[3] = {overlay, DepthColourMap(depth), DepthColourMap(rendered)};
    for (int c = 0; c < 3; ++c) {
      cv::Mat tile;
      cv::resize(tiles[c], tile, cv::Size(tile_w, tile_h), 0, 0,
                 c == 0 ? cv::INTER_AREA : cv::INTER_NEAREST);
      tile.copyTo(sheet(cv::Rect(c * tile_w, r * tile_h, tile_w, tile_h)));
    }
    cv::putText(sheet, absl::StrCat("frame ", index), cv::Point(6, r * tile_h + 18),
                cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
  }
  const char* titles[3] = {"masks (change detection)", "depth (raw sensor)",
                           "depth (rendered from mesh)"};
  for (int c = 0; c < 3; ++c) {
    cv::putText(sheet, titles[c], cv::Point(c * tile_w + 100, tile_h - 8),
                cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
  }
  return scene::WriteImage(path, sheet);
}

}  // namespace

absl::StatusOr<ProcessReport> ProcessScene(const fs::path& scene_dir,
                                           const ProcessOptions& options,
                                           const ProcessProgress& progress) {
  const auto start_total = Clock::now();
  DON_ASSIGN_OR_RETURN(const scene::SceneLog log, scene::SceneLog::Open(scene_dir));
  ProcessReport report;
  report.scene = scene_dir.string();
  std::vector<int> indices;
  for (int index : log.FrameIndices()) {
    if (log.HasImages(index)) indices.push_back(index);
  }
  report.frames = static_cast<int>(indices.size());

  // 0. The workspace: the scan's gaze point unless given.
  absl::StatusOr<Workspace> workspace = ResolveWorkspace(log, options.workspace);
  if (!workspace.ok() && static_cast<int>(indices.size()) < options.fusion.min_frames) {
    // Too few frames to fuse at all: fusion's own error says so more plainly.
    absl::Status fusion_error = FuseScene(log, options.fusion, nullptr).status();
    if (!fusion_error.ok()) return fusion_error;
  }
  if (!workspace.ok()) return workspace.status();
  report.workspace = *std::move(workspace);
  FusionOptions fusion_options = options.fusion;
  fusion_options.workspace_W.centre_W = report.workspace.centre_W;
  fusion_options.workspace_W.radius_m = report.workspace.radius_m;

  // 1. Fusion.
  auto start = Clock::now();
  scene::PlyData mesh;
  const fs::path pose_path = log.images_dir() / "pose_data.yaml";
  if (!options.force && NewerThan(log.mesh_path(), pose_path)) {
    DON_ASSIGN_OR_RETURN(mesh, scene::ReadPly(log.mesh_path()));
    report.fusion_skipped = true;
    report.frames_fused = -1;  // unknown: not rerun
  } else {
    FusionSummary summary;
    DON_ASSIGN_OR_RETURN(
        mesh, FuseScene(log, fusion_options, &summary, [&](int done, int total) {
          if (progress) progress("fusion", done, total);
        }));
    report.frames_fused = summary.frames_used;
    DON_RETURN_IF_ERROR(scene::WritePly(mesh, log.mesh_path()));
  }
  report.mesh_vertices = static_cast<int64_t>(mesh.vertices.size());
  report.mesh_triangles = static_cast<int64_t>(mesh.triangles.size());
  report.fusion_seconds = SecondsSince(start);
  if (mesh.triangles.empty()) {
    return absl::FailedPreconditionError(
        absl::StrCat("the reconstruction ", log.mesh_path().string(), " has no triangles"));
  }

  // 2 + 3. Change detection, then rendered depth and masks for every frame.
  bool outputs_complete = NewerThan(SummaryPath(log), log.mesh_path());
  for (size_t i = 0; outputs_complete && i < indices.size(); ++i) {
    outputs_complete = log.HasMask(indices[i]) && log.HasRenderedDepth(indices[i]);
  }
  const int summary_objects = outputs_complete ? ReadSummaryObjects(log) : -1;
  if (!options.force && outputs_complete && summary_objects > 0) {
    report.objects = summary_objects;
    report.render_skipped = true;
  } else {
    start = Clock::now();
    ChangeDetectionOptions detection_options = options.change_detection;
    detection_options.workspace_centre_W = report.workspace.centre_W;
    detection_options.workspace_radius_m = report.workspace.radius_m;
    detection_options.up_W = report.workspace.up_W;
    detection_options.camera_positions_W = report.workspace.camera_positions_W;
    absl::StatusOr<ChangeDetectionResult> detected = DetectObjects(mesh, detection_options);
    if (!detected.ok()) {
      return absl::Status(detected.status().code(),
                          absl::StrCat(detected.status().message(), " [workspace: ",
                                       report.workspace.Describe(), "]"));
    }
    const ChangeDetectionResult& detection = *detected;
    report.table_normal_W = detection.table_normal_W;
    report.table_offset = detection.table_offset;
    report.change_detection_seconds = SecondsSince(start);
    report.objects = static_cast<int>(detection.objects.size());
    if (report.objects > 255) {
      return absl::FailedPreconditionError(absl::StrFormat(
          "change detection found %d objects; instance masks hold at most 255", report.objects));
    }

    start = Clock::now();
    MeshDepthRenderer::Options render_options;
    render_options.num_threads = options.num_threads;
    DON_ASSIGN_OR_RETURN(std::unique_ptr<MeshDepthRenderer> renderer,
                         MeshDepthRenderer::Create(mesh.vertices, mesh.triangles, render_options));
    const geometry::PinholeCamera& camera = log.camera();
    cv::Mat depth_m, triangle_id;
    cv::Mat depth_mm(camera.height(), camera.width(), CV_16UC1);
    cv::Mat mask(camera.height(), camera.width(), CV_8UC1);
    cv::Mat instance(camera.height(), camera.width(), CV_8UC1);
    const bool write_instances = report.objects >= 2;
    int64_t object_pixels = 0;
    for (size_t i = 0; i < indices.size(); ++i) {
      const int index = indices[i];
      DON_ASSIGN_OR_RETURN(const geometry::RigidTransform X_WC, log.X_WC(index));
      DON_RETURN_IF_ERROR(renderer->Render(camera, X_WC, &depth_m, &triangle_id));
      int frame_object_pixels = 0;
      for (int v = 0; v < camera.height(); ++v) {
        const float* z = depth_m.ptr<float>(v);
        const int32_t* t = triangle_id.ptr<int32_t>(v);
        uint16_t* out_depth = depth_mm.ptr<uint16_t>(v);
        uint8_t* out_mask = mask.ptr<uint8_t>(v);
        uint8_t* out_instance = instance.ptr<uint8_t>(v);
        for (int u = 0; u < camera.width(); ++u) {
          const float z_mm = z[u] * 1000.f;
          out_depth[u] = (z_mm > 0.f && z_mm < 65535.f) ? static_cast<uint16_t>(z_mm + 0.5f) : 0;
          const int label = t[u] >= 0 ? detection.triangle_label[t[u]] : 0;
          out_instance[u] = static_cast<uint8_t>(label);
          out_mask[u] = label > 0;
          frame_object_pixels += label > 0;
        }
      }
      object_pixels += frame_object_pixels;
      report.frames_with_empty_mask += frame_object_pixels == 0;
      DON_RETURN_IF_ERROR(log.WriteRenderedDepthMm(index, depth_mm));
      DON_RETURN_IF_ERROR(log.WriteMask(index, mask));
      if (write_instances) {
        DON_RETURN_IF_ERROR(scene::WriteImage(InstanceMaskPath(log, index), instance));
      }
      if (progress) progress("render", static_cast<int>(i) + 1, static_cast<int>(indices.size()));
    }
    if (object_pixels == 0) {
      return absl::FailedPreconditionError(absl::StrFormat(
          "change detection found %d object(s), but none projects into any of the %d frames",
          report.objects, indices.size()));
    }
    DON_RETURN_IF_ERROR(WriteSummary(log, report.workspace, detection));
    report.render_seconds = SecondsSince(start);
  }

  // 4. Overview.
  if (options.write_overview) {
    start = Clock::now();
    const fs::path overview = scene_dir / "fusion_overview.png";
    if (!options.force && NewerThan(overview, SummaryPath(log))) {
      report.overview_skipped = true;
    } else {
      DON_RETURN_IF_ERROR(WriteOverview(log, indices, options.overview_frames, overview));
    }
    report.overview_seconds = SecondsSince(start);
  }
  report.total_seconds = SecondsSince(start_total);
  return report;
}

}  // namespace don::fusion
