#pragma once
// The simulator's object library: a curated set of tabletop objects (shoes, hats, mugs, plush
// toys, ...) loaded from the 3D models that Debian packages ship.
//
// Sources (all local files, nothing is downloaded):
//   - `sweethome3d-furniture`: `.sh3f` catalogs, zip files holding OBJ + MTL + textures and a
//     PluginFurnitureCatalog.properties with each model's name, category and size in cm.
//   - `libmujoco-samples`: the textured mug of MuJoCo's model/mug sample.
//   - `assimp-testmodels`: a few textured test models (Collada duck, OBJ spider, glTF truck).
//
// Every loaded ObjectModel is in its object frame O (see core/sim/mesh.h): metres, z up, origin
// at the centre of the bottom face of its bounding box.
//
// Conversion from the sources' conventions: Sweet Home 3D models are y up; a catalog's optional
// `modelRotation` (3x3, row-major, acting on column vectors) is applied first, then each axis is
// scaled so that the bounding box measures width (x) x height (y) x depth (z) as the catalog says
// (in cm; this is how Sweet Home 3D itself sizes a piece), then y up becomes z up with
// (x, y, z)_O = (x, -z, y), then the model is translated so that its bounding box's bottom centre
// is at the origin. The other sources follow the same path with a uniform scale.

#include <map>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "core/sim/mesh.h"

namespace don::sim {

struct ObjectLibraryOptions {
  /// Folder of Sweet Home 3D's `.sh3f` catalogs (Debian: sweethome3d-furniture). Empty: unused.
  std::string sweethome3d_dir = "/usr/share/sweethome3d/furniture";
  /// Folder of MuJoCo's sample models (Debian: libmujoco-samples). Empty: unused.
  std::string mujoco_samples_dir = "/usr/share/mujoco/model";
  /// Folder of Assimp's test models (Debian: assimp-testmodels). Empty: unused.
  std::string assimp_models_dir = "/usr/share/assimp/models";
  /// Maximum triangles per loaded object. A heavier model is simplified by vertex clustering
  /// (which keeps one uv per cluster); every curated model is below the default.
  int max_triangles = 60000;
  /// Side of the square procedural texture images, in pixels.
  int procedural_texture_size = 512;
};

/// What the library knows about an object without loading it.
struct ObjectInfo {
  std::string name;       ///< unique, lowercase, e.g. "sneakers", "slippers_checker"
  std::string category;   ///< "shoe", "hat", "mug", "plush", "toy", "kitchen" or "other"
  std::string source;     ///< package, file and model, e.g. "sweethome3d-furniture:Scopia.sh3f:..."
  bool textured = false;  ///< has an image texture (from the model or procedural)
};

/// A curated library of tabletop objects (roughly 5–40 cm) from Debian's model packages.
///
/// Create() scans the catalogs (names, categories, sizes; cheap). Load() reads, converts and caches
/// one model. Objects whose package folder is missing are left out of the library (List() says
/// what is available). Thread-safe: all methods may be called concurrently; copies share a cache.
class ObjectLibrary {
 public:
  /// Scans the catalogs. Fails (INTERNAL) if a present catalog lacks a curated model, i.e. the
  /// curated list and the installed package disagree; missing package folders are not errors.
  static absl::StatusOr<ObjectLibrary> Create(const ObjectLibraryOptions& options = {});

  /// All available curated objects, sorted by name.
  std::vector<ObjectInfo> List() const;

  /// The available objects of one category, sorted by name (empty for an unknown category).
  std::vector<ObjectInfo> ListCategory(const std::string& category) const;

  /// Loads an object in its object frame O (see the file comment); cached after the first call.
  /// NOT_FOUND (naming the object and a few valid names) for an unknown name; other errors name
  /// the file and the object.
  absl::StatusOr<std::shared_ptr<const ObjectModel>> Load(const std::string& name) const;

  /// Internal: one curated object, resolved against the installed packages.
  struct Entry;

 private:
  struct Cache;
  ObjectLibrary() = default;

  ObjectLibraryOptions options_;
  std::shared_ptr<const std::map<std::string, Entry>> entries_;  // by name
  std::shared_ptr<Cache> cache_;
};

}  // namespace don::sim
