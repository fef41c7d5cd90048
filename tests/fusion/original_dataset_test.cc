// The real log of the original DON dataset in ../shared/data/don_sample_log goes through the
// project's change detection on the log's own reconstruction (fusion_pointcloud.ply), with the
// workspace estimated from the log's 438 camera poses, and the frame's mask is compared with the
// log's image_masks/000000_mask.png. Skipped (with a message) when the data is absent.

#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>

#include "core/fusion/change_detection.h"
#include "core/fusion/cloud_mask.h"
#include "core/fusion/workspace.h"
#include "core/scene/ply_io.h"
#include "core/scene/scene_log.h"

namespace don::fusion {
namespace {

namespace fs = std::filesystem;

TEST(OriginalDatasetTest, ChangeDetectionOnTheLogsReconstructionMatchesItsMask) {
  const fs::path scene = fs::path(DON_SHARED_DATA_DIR) / "don_sample_log" / "2018-04-16-14-25-19";
  if (!fs::exists(scene)) GTEST_SKIP() << "shared data not found at " << scene;
  auto log = scene::SceneLog::Open(scene);
  ASSERT_TRUE(log.ok()) << log.status();
  auto cloud = scene::ReadPly(scene / "processed" / "fusion_pointcloud.ply");
  ASSERT_TRUE(cloud.ok()) << cloud.status();

  auto workspace = ResolveWorkspace(*log, WorkspaceOptions());
  ASSERT_TRUE(workspace.ok()) << workspace.status();
  ChangeDetectionOptions options;
  options.workspace_centre_W = workspace->centre_W;
  options.workspace_radius_m = workspace->radius_m;
  options.camera_positions_W = workspace->camera_positions_W;
  auto detection = DetectObjects(*cloud, options);
  ASSERT_TRUE(detection.ok()) << detection.status();
  // The log's world frame has z up (the robot's base): the table found without being told.
  EXPECT_GT(detection->table_normal_W.z(), 0.97);

  // The log's rendered depth was made with the undistorted pinhole model (K only).
  geometry::PinholeCamera::Options pinhole = log->camera().options();
  pinhole.distortion = geometry::Distortion();
  const geometry::PinholeCamera camera = geometry::PinholeCamera::Create(pinhole).value();
  auto rendered = log->ReadRenderedDepthMm(0);
  ASSERT_TRUE(rendered.ok()) << rendered.status();
  auto labels = LabelDepthImage(cloud->vertices, detection->vertex_label, *rendered, camera,
                                log->X_WC(0).value());
  ASSERT_TRUE(labels.ok()) << labels.status();
  const cv::Mat ours = *labels > 0;
  const cv::Mat theirs = log->ReadMask(0).value() > 0;
  const int both = cv::countNonZero(ours & theirs), any = cv::countNonZero(ours | theirs);
  ASSERT_GT(any, 0);
  const double iou = static_cast<double>(both) / any;
  std::printf("RESULT original_dataset_mask_iou=%.4f objects=%zu ours_px=%d theirs_px=%d "
              "gaze=(%.3f,%.3f,%.3f) table_normal=(%.3f,%.3f,%.3f)\n",
              iou, detection->objects.size(), cv::countNonZero(ours), cv::countNonZero(theirs),
              workspace->centre_W.x(), workspace->centre_W.y(), workspace->centre_W.z(),
              detection->table_normal_W.x(), detection->table_normal_W.y(),
              detection->table_normal_W.z());
  RecordProperty("mask_iou", std::to_string(iou));
  EXPECT_GE(iou, 0.9);
}

}  // namespace
}  // namespace don::fusion
