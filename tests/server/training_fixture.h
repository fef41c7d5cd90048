#pragma once
// Test fixture: processed scenes (tests/training/test_scenes.h: a textured box, 64x48 at camera
// scale 0.1) imported into a server data directory before the server starts, as if collected
// and processed there, plus a tiny training request on them (ResNet-18, 64x48, few steps).

#include <filesystem>
#include <string>
#include <vector>

#include "proto/don/v1/training.pb.h"
#include "server/resource_names.h"
#include "server/scene_store.h"
#include "server/sqlite_db.h"
#include "tests/training/test_scenes.h"

namespace don::server::testing {

/// Writes `count` processed scenes into <data_dir>/scenes and indexes them in the registry
/// `db` (<data_dir>/don.db's, or a shared PostgreSQL one); returns their names ("scenes/{id}").
/// Call while no server uses `data_dir`. Empty on failure. `camera_scale` of the 640x480
/// camera: 0.1 gives 64x48 frames.
inline std::vector<std::string> ImportProcessedScenesInto(SqlDb* db,
                                                          const std::filesystem::path& data_dir,
                                                          int count, double camera_scale = 0.1) {
  namespace fs = std::filesystem;
  fs::create_directories(data_dir);
  const fs::path work = data_dir / "import-work";
  const std::vector<fs::path> made =
      training::testing::MakeProcessedScenes(work, count, camera_scale);
  if (static_cast<int>(made.size()) != count) return {};
  auto store = SceneStore::Create(db, data_dir / "scenes");
  if (!store.ok()) return {};
  std::vector<std::string> names;
  for (int i = 0; i < count; ++i) {
    const std::string id = "box" + std::to_string(i);
    auto staging = (*store)->MakeStagingDir(id);
    if (!staging.ok()) return {};
    fs::remove_all(*staging);
    fs::rename(made[i], *staging);
    SceneRecord record;
    record.id = id;
    record.objects = {"box"};
    auto log = scene::SceneLog::Open(*staging);
    if (!log.ok()) return {};
    record.frame_count = static_cast<int>(log->frames().size());
    if (!(*store)->Commit(record).ok()) return {};
    names.push_back(MakeName("scenes", id));
  }
  fs::remove_all(work);
  return names;
}

/// ImportProcessedScenesInto <data_dir>/don.db (the SQLite registry).
inline std::vector<std::string> ImportProcessedScenes(const std::filesystem::path& data_dir,
                                                      int count, double camera_scale = 0.1) {
  std::filesystem::create_directories(data_dir);
  auto db = SqliteDb::Open(data_dir / "don.db");
  if (!db.ok()) return {};
  return ImportProcessedScenesInto(db->get(), data_dir, count, camera_scale);
}

/// A training request that finishes in seconds on the imported scenes.
inline v1::SubmitTrainingRequest TinyTraining(const std::vector<std::string>& scenes, int steps,
                                              int checkpoint_every = 2) {
  v1::SubmitTrainingRequest request;
  for (const std::string& scene : scenes) request.add_scenes(scene);
  request.set_preset("cpu-default");
  v1::TrainingOverrides* o = request.mutable_overrides();
  o->set_steps(steps);
  o->set_image_width(64);  // 64x48, the scenes' own size
  o->set_descriptor_dim(3);
  o->set_backbone("resnet18");
  o->set_pairs_per_step(1);
  o->set_matches_per_pair(200);
  o->set_checkpoint_every(checkpoint_every);
  o->set_min_pair_distance_m(0.05);
  o->set_seed(3);
  return request;
}

}  // namespace don::server::testing
