#include "core/sim/object_library.h"

#include <algorithm>
#include <filesystem>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace don::sim {
namespace {

using ::testing::HasSubstr;

/// Skips the test unless the Debian model packages are installed.
#define SKIP_UNLESS_PACKAGES_INSTALLED()                                                        \
  do {                                                                                          \
    const ObjectLibraryOptions defaults;                                                        \
    for (const std::string& dir :                                                               \
         {defaults.sweethome3d_dir, defaults.mujoco_samples_dir, defaults.assimp_models_dir}) { \
      if (!std::filesystem::is_directory(dir)) {                                                \
        GTEST_SKIP() << dir << " is missing: install sweethome3d-furniture, "                   \
                     << "libmujoco-samples and assimp-testmodels";                              \
      }                                                                                         \
    }                                                                                           \
  } while (false)

/// One library for the whole test program, so that each model is loaded at most once.
const ObjectLibrary& Library() {
  static const ObjectLibrary* library = [] {
    absl::StatusOr<ObjectLibrary> created = ObjectLibrary::Create();
    EXPECT_TRUE(created.ok()) << created.status();
    return created.ok() ? new ObjectLibrary(*std::move(created)) : nullptr;
  }();
  return *library;
}

int CountTextured(const std::vector<ObjectInfo>& infos) {
  int count = 0;
  for (const ObjectInfo& info : infos) count += info.textured ? 1 : 0;
  return count;
}

TEST(ObjectLibraryTest, ListsCuratedObjectsByCategory) {
  SKIP_UNLESS_PACKAGES_INSTALLED();
  const std::vector<ObjectInfo> all = Library().List();
  EXPECT_GE(CountTextured(all), 20);
  EXPECT_GE(Library().ListCategory("shoe").size(), 4u);
  EXPECT_GE(Library().ListCategory("hat").size(), 3u);
  EXPECT_GE(Library().ListCategory("mug").size(), 2u);
  EXPECT_GE(Library().ListCategory("plush").size(), 2u);
  EXPECT_TRUE(Library().ListCategory("no-such-category").empty());

  std::set<std::string> names;
  for (const ObjectInfo& info : all) {
    EXPECT_TRUE(names.insert(info.name).second) << "duplicate name " << info.name;
    for (char c : info.name) {
      EXPECT_TRUE((c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_')
          << "name '" << info.name << "' is not lowercase";
    }
    EXPECT_FALSE(info.category.empty()) << info.name;
    EXPECT_FALSE(info.source.empty()) << info.name;
  }
  EXPECT_TRUE(names.count("sneakers"));
  EXPECT_TRUE(names.count("mug"));
}

TEST(ObjectLibraryTest, LoadsTexturedShoeInObjectFrame) {
  SKIP_UNLESS_PACKAGES_INSTALLED();
  absl::StatusOr<std::shared_ptr<const ObjectModel>> loaded = Library().Load("sneakers");
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  const ObjectModel& model = **loaded;
  EXPECT_EQ(model.name, "sneakers");
  EXPECT_EQ(model.category, "shoe");
  const TriangleMesh& mesh = model.mesh;
  ASSERT_GT(mesh.triangles.size(), 100u);
  EXPECT_EQ(mesh.uvs.size(), mesh.vertices.size());
  EXPECT_EQ(mesh.triangle_materials.size(), mesh.triangles.size());
  EXPECT_TRUE(mesh.HasTexture());
  for (const Material& material : mesh.materials) {
    if (material.texture) {
      EXPECT_EQ(material.texture->type(), CV_8UC3);
      EXPECT_GT(material.texture->rows, 0);
    }
  }
  for (const Eigen::Vector3i& triangle : mesh.triangles) {
    for (int k = 0; k < 3; ++k) {
      ASSERT_GE(triangle[k], 0);
      ASSERT_LT(triangle[k], static_cast<int>(mesh.vertices.size()));
    }
  }
  // Bottom centre at the origin, z up, sized as the catalog says: 28.3 (width, x) x 35.6 (depth,
  // y) x 11.7 (height, z) cm.
  const Eigen::AlignedBox3f box = mesh.Bounds();
  EXPECT_NEAR(box.min().z(), 0.0f, 1e-4f);
  EXPECT_NEAR(box.center().x(), 0.0f, 1e-4f);
  EXPECT_NEAR(box.center().y(), 0.0f, 1e-4f);
  EXPECT_NEAR(box.sizes().x(), 0.283f, 1e-3f);
  EXPECT_NEAR(box.sizes().y(), 0.356f, 1e-3f);
  EXPECT_NEAR(box.sizes().z(), 0.117f, 1e-3f);
}

TEST(ObjectLibraryTest, SingleShoeIsTheRightHalfOfThePair) {
  SKIP_UNLESS_PACKAGES_INSTALLED();
  for (const std::string& name : {"sneakers", "mocassin", "bootie", "slippers", "woman_shoes"}) {
    const std::shared_ptr<const ObjectModel> pair = Library().Load(name).value();
    const std::shared_ptr<const ObjectModel> single = Library().Load(name + "_single").value();
    EXPECT_EQ(single->category, "shoe");
    EXPECT_THAT(single->source, HasSubstr("the +x shoe of the pair"));
    const TriangleMesh& mesh = single->mesh;
    ASSERT_FALSE(mesh.triangles.empty()) << name;
    EXPECT_EQ(mesh.triangle_materials.size(), mesh.triangles.size());
    EXPECT_TRUE(mesh.uvs.empty() || mesh.uvs.size() == mesh.vertices.size()) << name;
    for (const Eigen::Vector3i& triangle : mesh.triangles) {
      for (int k = 0; k < 3; ++k) {
        ASSERT_GE(triangle[k], 0);
        ASSERT_LT(triangle[k], static_cast<int>(mesh.vertices.size()));
      }
    }
    // One of two mirrored shoes: about half the triangles, and every vertex used.
    const double ratio = static_cast<double>(mesh.triangles.size()) / pair->mesh.triangles.size();
    EXPECT_GT(ratio, 0.35) << name;
    EXPECT_LT(ratio, 0.65) << name;
    std::vector<bool> used(mesh.vertices.size(), false);
    for (const Eigen::Vector3i& triangle : mesh.triangles) {
      for (int k = 0; k < 3; ++k) used[triangle[k]] = true;
    }
    EXPECT_EQ(std::count(used.begin(), used.end(), false), 0) << name;
    // At the pair's scale (as high; the pair's shoes are staggered along y, so the pair's box
    // is up to a fifth longer than one shoe), narrower, re-centred on the origin.
    const Eigen::AlignedBox3f box = mesh.Bounds();
    const Eigen::AlignedBox3f pair_box = pair->mesh.Bounds();
    EXPECT_NEAR(box.min().z(), 0.0f, 1e-4f) << name;
    EXPECT_NEAR(box.center().x(), 0.0f, 1e-4f) << name;
    EXPECT_NEAR(box.center().y(), 0.0f, 1e-4f) << name;
    EXPECT_LE(box.sizes().y(), pair_box.sizes().y() + 1e-4f) << name;
    EXPECT_GT(box.sizes().y(), 0.8f * pair_box.sizes().y()) << name;
    EXPECT_NEAR(box.sizes().z(), pair_box.sizes().z(), 0.1f * pair_box.sizes().z()) << name;
    EXPECT_LT(box.sizes().x(), 0.7f * pair_box.sizes().x()) << name;
    EXPECT_GT(box.sizes().x(), 0.3f * pair_box.sizes().x()) << name;
  }
}

TEST(ObjectLibraryTest, AppliesCatalogModelRotation) {
  SKIP_UNLESS_PACKAGES_INSTALLED();
  // The mocassin's catalog entry rotates the model by 180 degrees about y; its size is
  // 22.2 x 28.3 x 10.6 cm (width x depth x height).
  absl::StatusOr<std::shared_ptr<const ObjectModel>> loaded = Library().Load("mocassin");
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  const Eigen::AlignedBox3f box = (*loaded)->mesh.Bounds();
  EXPECT_NEAR(box.min().z(), 0.0f, 1e-4f);
  EXPECT_NEAR(box.sizes().x(), 0.222f, 1e-3f);
  EXPECT_NEAR(box.sizes().y(), 0.283f, 1e-3f);
  EXPECT_NEAR(box.sizes().z(), 0.106f, 1e-3f);
}

TEST(ObjectLibraryTest, LoadsMujocoMugAndProceduralVariant) {
  SKIP_UNLESS_PACKAGES_INSTALLED();
  absl::StatusOr<std::shared_ptr<const ObjectModel>> mug = Library().Load("mug");
  ASSERT_TRUE(mug.ok()) << mug.status();
  EXPECT_TRUE((*mug)->mesh.HasTexture());
  const Eigen::AlignedBox3f box = (*mug)->mesh.Bounds();
  EXPECT_NEAR(box.min().z(), 0.0f, 1e-4f);
  // MuJoCo's mug is about 8 cm tall and, with its handle, 12 cm long.
  EXPECT_GT(box.sizes().z(), 0.05f);
  EXPECT_LT(box.sizes().maxCoeff(), 0.2f);

  absl::StatusOr<std::shared_ptr<const ObjectModel>> checker = Library().Load("slippers_checker");
  ASSERT_TRUE(checker.ok()) << checker.status();
  const TriangleMesh& mesh = (*checker)->mesh;
  EXPECT_TRUE(mesh.HasTexture());
  ASSERT_EQ(mesh.uvs.size(), mesh.vertices.size());
  for (const Eigen::Vector2f& uv : mesh.uvs) {
    ASSERT_GE(uv.minCoeff(), -1e-5f);
    ASSERT_LE(uv.maxCoeff(), 1.0f + 1e-5f);
  }
}

TEST(ObjectLibraryTest, EveryCuratedObjectLoadsOnTheTable) {
  SKIP_UNLESS_PACKAGES_INSTALLED();
  for (const ObjectInfo& info : Library().List()) {
    SCOPED_TRACE(info.name);
    absl::StatusOr<std::shared_ptr<const ObjectModel>> loaded = Library().Load(info.name);
    ASSERT_TRUE(loaded.ok()) << loaded.status();
    const TriangleMesh& mesh = (*loaded)->mesh;
    EXPECT_GT(mesh.triangles.size(), 100u);
    EXPECT_LE(mesh.triangles.size(), 60000u);
    EXPECT_EQ(mesh.HasTexture(), info.textured);
    EXPECT_EQ(mesh.uvs.size(), info.textured ? mesh.vertices.size() : 0u);
    const Eigen::AlignedBox3f box = mesh.Bounds();
    EXPECT_NEAR(box.min().z(), 0.0f, 1e-4f);
    EXPECT_NEAR(box.center().x(), 0.0f, 1e-4f);
    EXPECT_NEAR(box.center().y(), 0.0f, 1e-4f);
    EXPECT_GE(box.sizes().maxCoeff(), 0.05f);
    EXPECT_LE(box.sizes().maxCoeff(), 0.45f);
  }
}

TEST(ObjectLibraryTest, GeneratesUvsForTexturedModelWithoutThem) {
  SKIP_UNLESS_PACKAGES_INSTALLED();
  // The toy train's MTL maps a wood texture but its OBJ has no texture coordinates.
  absl::StatusOr<std::shared_ptr<const ObjectModel>> loaded = Library().Load("toy_train");
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  const TriangleMesh& mesh = (*loaded)->mesh;
  EXPECT_TRUE(mesh.HasTexture());
  ASSERT_EQ(mesh.uvs.size(), mesh.vertices.size());
  Eigen::AlignedBox2f uv_box;
  for (const Eigen::Vector2f& uv : mesh.uvs) uv_box.extend(uv);
  EXPECT_GE(uv_box.min().minCoeff(), -1e-5f);
  EXPECT_LE(uv_box.max().maxCoeff(), 1.0f + 1e-5f);
  EXPECT_GT(uv_box.sizes().minCoeff(), 0.1f);
}

TEST(ObjectLibraryTest, SimplifiesModelsAboveTriangleLimit) {
  SKIP_UNLESS_PACKAGES_INSTALLED();
  ObjectLibraryOptions options;
  options.max_triangles = 3000;
  absl::StatusOr<ObjectLibrary> library = ObjectLibrary::Create(options);
  ASSERT_TRUE(library.ok()) << library.status();
  absl::StatusOr<std::shared_ptr<const ObjectModel>> loaded = library->Load("cup");  // ~30k
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  const TriangleMesh& mesh = (*loaded)->mesh;
  EXPECT_LE(mesh.triangles.size(), 3000u);
  EXPECT_GT(mesh.triangles.size(), 300u);
  EXPECT_EQ(mesh.uvs.size(), mesh.vertices.size());
  EXPECT_EQ(mesh.triangle_materials.size(), mesh.triangles.size());
  EXPECT_NEAR(mesh.Bounds().sizes().x(), 0.12f, 1e-3f);
  EXPECT_NEAR(mesh.Bounds().min().z(), 0.0f, 1e-4f);
}

TEST(ObjectLibraryTest, CachesLoadedModelsAcrossThreads) {
  SKIP_UNLESS_PACKAGES_INSTALLED();
  std::vector<std::shared_ptr<const ObjectModel>> models(2);
  std::vector<std::thread> threads;
  for (size_t i = 0; i < models.size(); ++i) {
    threads.emplace_back([&models, i] {
      absl::StatusOr<std::shared_ptr<const ObjectModel>> loaded = Library().Load("cup");
      if (loaded.ok()) models[i] = *loaded;
    });
  }
  for (std::thread& thread : threads) thread.join();
  ASSERT_NE(models[0], nullptr);
  EXPECT_EQ(models[0], models[1]);
  absl::StatusOr<std::shared_ptr<const ObjectModel>> again = Library().Load("cup");
  ASSERT_TRUE(again.ok());
  EXPECT_EQ(*again, models[0]);
}

TEST(ObjectLibraryTest, UnknownNameIsNotFound) {
  SKIP_UNLESS_PACKAGES_INSTALLED();
  absl::StatusOr<std::shared_ptr<const ObjectModel>> loaded = Library().Load("snekers");
  ASSERT_FALSE(loaded.ok());
  EXPECT_EQ(loaded.status().code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(loaded.status().message(), HasSubstr("'snekers'"));
  EXPECT_THAT(loaded.status().message(), HasSubstr("sneakers"));
}

TEST(ObjectLibraryTest, MissingPackageFoldersLeaveObjectsOut) {
  ObjectLibraryOptions options;
  options.sweethome3d_dir = "/nonexistent/sweethome3d";
  options.mujoco_samples_dir = "";
  options.assimp_models_dir = "/nonexistent/assimp";
  absl::StatusOr<ObjectLibrary> library = ObjectLibrary::Create(options);
  ASSERT_TRUE(library.ok()) << library.status();
  EXPECT_TRUE(library->List().empty());
  EXPECT_EQ(library->Load("sneakers").status().code(), absl::StatusCode::kNotFound);
}

}  // namespace
}  // namespace don::sim
