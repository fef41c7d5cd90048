#include "core/sim/keypoints.h"

#include <cmath>
#include <filesystem>
#include <random>

#include <unistd.h>

#include "absl/strings/match.h"
#include "core/sim/ground_truth.h"
#include "core/sim/keypoint_projection.h"
#include "core/sim/object_library.h"
#include "core/sim/world.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace don::sim {
namespace {

using ::testing::HasSubstr;

bool PackagesInstalled() {
  const ObjectLibraryOptions defaults;
  for (const std::string& dir :
       {defaults.sweethome3d_dir, defaults.mujoco_samples_dir, defaults.assimp_models_dir}) {
    if (!std::filesystem::is_directory(dir)) return false;
  }
  return true;
}

#define SKIP_UNLESS_PACKAGES_INSTALLED()                                                       \
  if (!PackagesInstalled())                                                                    \
  GTEST_SKIP() << "install sweethome3d-furniture, libmujoco-samples and assimp-testmodels"

const ObjectLibrary& Library() {
  static const ObjectLibrary* library = new ObjectLibrary(ObjectLibrary::Create().value());
  return *library;
}

std::shared_ptr<const ObjectModel> Load(const std::string& name) {
  return Library().Load(name).value();
}

// One object at the workspace centre with yaw `yaw_rad` and a deformation, committed.
struct Scene {
  std::unique_ptr<SimWorld> world;
  geometry::RigidTransform X_WO;
  std::vector<PosedKeypoint> keypoints;
};

Scene Place(const std::string& name, double yaw_rad, const Deformation& deformation) {
  Scene scene;
  scene.world = SimWorld::Create().value();
  auto model = Load(name);
  scene.X_WO = geometry::RigidTransform::Identity();
  scene.X_WO.translation() = scene.world->workspace_centre_W() + Eigen::Vector3d(0.02, -0.01, 0);
  scene.X_WO.rotate(Eigen::AngleAxisd(yaw_rad, Eigen::Vector3d::UnitZ()));
  const int id = scene.world->AddObject(model, scene.X_WO, deformation).value();
  EXPECT_TRUE(scene.world->Commit().ok());
  scene.keypoints =
      PoseKeypoints(*model, ComputeKeypoints(*model).value(), scene.X_WO, deformation, id);
  return scene;
}

const KeypointObservation& Find(const std::vector<KeypointObservation>& observations,
                                const std::string& name) {
  for (const auto& o : observations) {
    if (o.keypoint.name == name) return o;
  }
  ADD_FAILURE() << "no keypoint " << name;
  static const KeypointObservation none;
  return none;
}

TEST(KeypointsTest, ShoesAndMugsHaveTheirKeypointsOnMeshVertices) {
  SKIP_UNLESS_PACKAGES_INSTALLED();
  for (const ObjectInfo& info : Library().ListCategory("shoe")) {
    ASSERT_TRUE(HasKeypoints(info.name)) << info.name;
    const auto names = KeypointNames(info.name);
    EXPECT_THAT(names, ::testing::IsSupersetOf({"heel", "toe"})) << info.name;
  }
  for (const ObjectInfo& info : Library().ListCategory("mug")) {
    if (info.name == "coffee_cup_tall") continue;  // a lidded paper cup: no handle, no front
    ASSERT_TRUE(HasKeypoints(info.name)) << info.name;
    EXPECT_THAT(KeypointNames(info.name), ::testing::Contains("handle")) << info.name;
    EXPECT_THAT(KeypointNames(info.name), ::testing::Contains("rim_front")) << info.name;
  }
  for (const std::string& name : ObjectsWithKeypoints()) {
    auto model = Load(name);
    auto keypoints = ComputeKeypoints(*model);
    ASSERT_TRUE(keypoints.ok()) << keypoints.status();
    ASSERT_EQ(keypoints->size(), KeypointNames(name).size());
    for (const ObjectKeypoint& k : *keypoints) {
      ASSERT_GE(k.vertex_index, 0);
      EXPECT_EQ(k.p_O, model->mesh.vertices[static_cast<size_t>(k.vertex_index)]) << name;
    }
  }
}

TEST(KeypointsTest, HeelIsAtTheRearOfTheShoeAndToeAtTheFront) {
  SKIP_UNLESS_PACKAGES_INSTALLED();
  // Heel and toe are the two ends of the shoe's long horizontal extent: far apart, low, and at
  // opposite ends of the shoe's mask in a render.
  for (const std::string& name : {"sneakers", "mocassin", "bootie", "woman_shoes",
                                  "sneakers_single", "bootie_single", "woman_shoes_single"}) {
    auto model = Load(name);
    const auto keypoints = ComputeKeypoints(*model).value();
    const ObjectKeypoint heel = FindKeypoint(keypoints, name, "heel").value();
    const ObjectKeypoint toe = FindKeypoint(keypoints, name, "toe").value();
    const Eigen::Vector3f size = model->mesh.Bounds().sizes();
    // At least half the box's longer horizontal side apart, and low (the sole half).
    EXPECT_GT((heel.p_O - toe.p_O).head<2>().norm(), 0.5f * size.head<2>().maxCoeff()) << name;
    EXPECT_LT(toe.p_O.z(), 0.6f * size.z()) << name;

    // Rendered from straight above: both project onto the shoe, at the two ends of its mask
    // along the heel-toe direction.
    Scene scene = Place(name, 0.7, Deformation{});
    const Eigen::Vector3d centre = scene.X_WO.translation();
    const geometry::PinholeCamera camera = geometry::PinholeCamera::Carmine();
    const geometry::RigidTransform X_WC =
        geometry::LookAt(centre + Eigen::Vector3d(0, -0.01, 0.6), centre, Eigen::Vector3d::UnitY());
    const RenderOutput render = scene.world->Render(camera, X_WC).value();
    const auto seen = ProjectKeypoints(scene.keypoints, camera, X_WC, render.instance,
                                       render.depth_m);
    const KeypointObservation& h = Find(seen, "heel");
    const KeypointObservation& t = Find(seen, "toe");
    ASSERT_TRUE(h.in_view && t.in_view) << name;
    const Eigen::Vector2d axis = (t.uv - h.uv).normalized();
    const bool single = absl::EndsWith(name, "_single");
    double lo = 1e9, hi = -1e9;
    for (int v = 0; v < render.instance.rows; ++v)
      for (int u = 0; u < render.instance.cols; ++u)
        // The shoe at +x of the pair (the keypoints' shoe; see keypoints.cc), by the
        // ground-truth surface point of each pixel; a single shoe is all of it.
        if (render.instance.at<uint16_t>(v, u) == 1 &&
            (single || render.surface_O.at<cv::Vec3f>(v, u)[0] > 0.03f)) {
          const double s = axis.dot(Eigen::Vector2d(u, v));
          lo = std::min(lo, s);
          hi = std::max(hi, s);
        }
    ASSERT_LT(lo, hi) << name;
    // Within the last fifth of the shoe's length at either end (a boot's shaft can overhang
    // its heel seen from above: the bootie's heel is 14% in from the mask's rear end).
    EXPECT_LT(axis.dot(h.uv) - lo, 0.2 * (hi - lo)) << name << ": heel not at the rear";
    EXPECT_LT(hi - axis.dot(t.uv), 0.2 * (hi - lo)) << name << ": toe not at the front";
  }
}

TEST(KeypointProjectionTest, VisibleKeypointsLandOnTheirOwnSurfacePointEvenDeformed) {
  SKIP_UNLESS_PACKAGES_INSTALLED();
  const geometry::PinholeCamera camera = geometry::PinholeCamera::Carmine();
  int checked = 0;
  for (const std::string& name : {"sneakers", "bootie", "mug"}) {
    const Deformation bent{0.85, 0.35, 3.5};
    Scene scene = Place(name, -0.4, bent);
    Scene rigid = Place(name, -0.4, Deformation{});
    const Eigen::Vector3d centre = scene.X_WO.translation() + Eigen::Vector3d(0, 0, 0.05);
    for (const Eigen::Vector3d& eye_offset :
         {Eigen::Vector3d(0.3, 0.0, 0.35), Eigen::Vector3d(-0.3, 0.1, 0.35),
          Eigen::Vector3d(0.05, 0.35, 0.3), Eigen::Vector3d(0.0, -0.35, 0.3)}) {
      const geometry::RigidTransform X_WC = geometry::LookAt(centre + eye_offset, centre);
      const RenderOutput render = scene.world->Render(camera, X_WC).value();
      const auto seen = ProjectKeypoints(scene.keypoints, camera, X_WC, render.instance,
                                         render.depth_m);
      for (size_t k = 0; k < seen.size(); ++k) {
        const KeypointObservation& o = seen[k];
        if (!o.visible) continue;
        // The pixel shows the object, and the surface point it sees (the renderer's own
        // ground truth, through its own deformation of the mesh) is the keypoint's rest point.
        ASSERT_EQ(render.instance.at<uint16_t>(o.pixel), 1);
        const cv::Vec3f s = render.surface_O.at<cv::Vec3f>(o.pixel);
        // Keypoints are extreme points, often seen edge-on, where one pixel spans several
        // millimetres of surface: 1 cm, the visibility test's depth tolerance.
        EXPECT_LT((Eigen::Vector3f(s[0], s[1], s[2]) - o.keypoint.p_O).norm(), 0.01f)
            << name << " " << o.keypoint.name;
        EXPECT_LT((o.uv - Eigen::Vector2d(o.pixel.x, o.pixel.y)).norm(), 1.5);
        ++checked;
      }
    }
    // The deformation really moves the keypoints (so the check above could fail).
    double moved = 0;
    for (size_t k = 0; k < scene.keypoints.size(); ++k) {
      moved = std::max(moved, (scene.keypoints[k].p_W - rigid.keypoints[k].p_W).norm());
    }
    EXPECT_GT(moved, 0.01) << name;
  }
  EXPECT_GE(checked, 12);
}

TEST(KeypointProjectionTest, HiddenOrOutOfViewKeypointsAreNotVisible) {
  SKIP_UNLESS_PACKAGES_INSTALLED();
  const geometry::PinholeCamera camera = geometry::PinholeCamera::Carmine();
  Scene scene = Place("sneakers", 0.0, Deformation{});
  const auto keypoints = ComputeKeypoints(*Load("sneakers")).value();
  const ObjectKeypoint heel = FindKeypoint(keypoints, "sneakers", "heel").value();
  const ObjectKeypoint toe = FindKeypoint(keypoints, "sneakers", "toe").value();
  // Low, in front of the toe, looking back along the shoe: the toe faces the camera, the heel
  // is behind the shoe.
  const Eigen::Vector3d toe_W = scene.X_WO * toe.p_O.cast<double>();
  const Eigen::Vector3d heel_W = scene.X_WO * heel.p_O.cast<double>();
  const Eigen::Vector3d forward = (toe_W - heel_W).normalized();
  const Eigen::Vector3d eye = toe_W + 0.35 * forward + Eigen::Vector3d(0, 0, 0.04);
  geometry::RigidTransform X_WC = geometry::LookAt(eye, heel_W);
  RenderOutput render = scene.world->Render(camera, X_WC).value();
  auto seen = ProjectKeypoints(scene.keypoints, camera, X_WC, render.instance, render.depth_m);
  EXPECT_TRUE(Find(seen, "toe").visible);
  EXPECT_TRUE(Find(seen, "heel").in_view);
  EXPECT_FALSE(Find(seen, "heel").visible);
  EXPECT_EQ(Find(seen, "heel").pixel, cv::Point(-1, -1));

  // Something in front of everything (depth 5 cm everywhere): nothing visible, all in view.
  const cv::Mat near(render.depth_m.size(), CV_32FC1, cv::Scalar(0.05));
  seen = ProjectKeypoints(scene.keypoints, camera, X_WC, render.instance, near);
  EXPECT_TRUE(Find(seen, "toe").in_view);
  EXPECT_FALSE(Find(seen, "toe").visible);
  // Another object's id at the true depth: not visible either.
  seen = ProjectKeypoints(scene.keypoints, camera, X_WC,
                          cv::Mat(render.instance.size(), CV_16UC1, cv::Scalar(2)),
                          render.depth_m);
  EXPECT_FALSE(Find(seen, "toe").visible);

  // Looking away from the shoe: nothing in view.
  X_WC = geometry::LookAt(eye, eye + forward);
  render = scene.world->Render(camera, X_WC).value();
  seen = ProjectKeypoints(scene.keypoints, camera, X_WC, render.instance, render.depth_m);
  for (const auto& o : seen) {
    EXPECT_FALSE(o.in_view) << o.keypoint.name;
    EXPECT_FALSE(o.visible) << o.keypoint.name;
  }
}

TEST(KeypointsTest, UnknownNamesGiveErrorsNamingThemAndTheValidOnes) {
  SKIP_UNLESS_PACKAGES_INSTALLED();
  const auto keypoints = ComputeKeypoints(*Load("sneakers")).value();
  const auto missing = FindKeypoint(keypoints, "sneakers", "nose");
  ASSERT_EQ(missing.status().code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(missing.status().message(), HasSubstr("'nose'"));
  EXPECT_THAT(missing.status().message(), HasSubstr("heel"));
  EXPECT_THAT(missing.status().message(), HasSubstr("toe"));
  const auto none = ComputeKeypoints(*Load("rubiks_cube"));
  ASSERT_EQ(none.status().code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(none.status().message(), HasSubstr("rubiks_cube"));
  EXPECT_THAT(none.status().message(), HasSubstr("sneakers"));
  EXPECT_FALSE(HasKeypoints("rubiks_cube"));
  EXPECT_TRUE(KeypointNames("rubiks_cube").empty());
}

TEST(KeypointProjectionTest, WorldDescriptionRoundTripsForKeypointsFromDisk) {
  SKIP_UNLESS_PACKAGES_INSTALLED();
  Scene scene = Place("bootie", 1.1, Deformation{0.9, -0.2, 2.0});
  const std::filesystem::path path =
      std::filesystem::temp_directory_path() / ("keypoints_world_" + std::to_string(getpid()) +
                                                ".yaml");
  ASSERT_TRUE(scene.world->WriteDescription(path).ok());
  auto objects = ReadWorldObjects(path);
  std::filesystem::remove(path);
  ASSERT_TRUE(objects.ok()) << objects.status();
  ASSERT_EQ(objects->size(), 1u);
  const WorldObjectRecord& r = objects->front();
  EXPECT_EQ(r.name, "bootie");
  EXPECT_EQ(r.category, "shoe");
  EXPECT_EQ(r.instance_id, 1);
  auto model = Load("bootie");
  const auto from_disk = PoseKeypoints(*model, ComputeKeypoints(*model).value(), r.X_WO,
                                       r.deformation, r.instance_id);
  ASSERT_EQ(from_disk.size(), scene.keypoints.size());
  for (size_t k = 0; k < from_disk.size(); ++k) {
    EXPECT_LT((from_disk[k].p_W - scene.keypoints[k].p_W).norm(), 1e-5);
  }
  EXPECT_EQ(ReadWorldObjects("/nonexistent/world.yaml").status().code(),
            absl::StatusCode::kNotFound);
}

}  // namespace
}  // namespace don::sim
