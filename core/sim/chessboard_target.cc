#include "core/sim/chessboard_target.h"

#include <array>
#include <cmath>

#include "core/common/status_macros.h"

namespace don::sim {
namespace {

// Half extents of the top face, metres.
Eigen::Vector2d HalfSize(const ChessboardTargetOptions& o) {
  return 0.5 * o.square_size_m *
         Eigen::Vector2d(o.inner_cols + 1 + 2 * o.margin_squares,
                         o.inner_rows + 1 + 2 * o.margin_squares);
}

}  // namespace

geometry::RigidTransform ChessboardTargetX_OB(const ChessboardTargetOptions& o) {
  geometry::RigidTransform X_OB = geometry::RigidTransform::Identity();
  X_OB.linear() = Eigen::Vector3d(1, -1, -1).asDiagonal();
  // The checkered area's centre (corner coordinates ((cols-1)/2, (rows-1)/2) in B) is at the
  // top face's centre.
  X_OB.translation() = Eigen::Vector3d(-0.5 * (o.inner_cols - 1) * o.square_size_m,
                                       0.5 * (o.inner_rows - 1) * o.square_size_m, o.thickness_m);
  return X_OB;
}

std::shared_ptr<ObjectModel> MakeChessboardTarget(const ChessboardTargetOptions& o) {
  DON_CHECK(o.inner_cols >= 2 && o.inner_rows >= 2);
  DON_CHECK(o.square_size_m > 0 && o.thickness_m > 0 && o.margin_squares >= 0);
  DON_CHECK(o.texture_px_per_square >= 2);
  const Eigen::Vector2d half = HalfSize(o);
  const geometry::RigidTransform X_BO = ChessboardTargetX_OB(o).inverse();

  // Texture: texel (column c, row r) covers the top face at s = (c + 0.5) / W and
  // t = 1 - (r + 0.5) / H (OBJ convention: t = 0 at the bottom row), i.e. at
  // x_O = -half.x + s * 2 half.x, y_O = -half.y + t * 2 half.y.
  const int width =
      static_cast<int>(std::lround(2 * half.x() / o.square_size_m * o.texture_px_per_square));
  const int height =
      static_cast<int>(std::lround(2 * half.y() / o.square_size_m * o.texture_px_per_square));
  auto texture = std::make_shared<cv::Mat>(height, width, CV_8UC3);
  for (int r = 0; r < height; ++r) {
    for (int c = 0; c < width; ++c) {
      const double s = (c + 0.5) / width, t = 1.0 - (r + 0.5) / height;
      const Eigen::Vector3d p_O(-half.x() + s * 2 * half.x(), -half.y() + t * 2 * half.y(),
                                o.thickness_m);
      const Eigen::Vector3d p_B = X_BO * p_O;
      // Square (i, j) spans corner coordinates [i - 1, i] x [j - 1, j]; (i + j) even = black.
      const double i = std::floor(p_B.x() / o.square_size_m) + 1;
      const double j = std::floor(p_B.y() / o.square_size_m) + 1;
      const bool inside = i >= 0 && i <= o.inner_cols && j >= 0 && j <= o.inner_rows;
      const bool black = inside && std::fmod(i + j, 2.0) == 0.0;
      const uint8_t grey = black ? 20 : 235;
      texture->at<cv::Vec3b>(r, c) = cv::Vec3b(grey, grey, grey);
    }
  }

  auto model = std::make_shared<ObjectModel>();
  model->name = "chessboard_target";
  model->category = "other";
  model->source = "procedural";
  TriangleMesh& mesh = model->mesh;
  Material top;
  top.name = "chessboard";
  top.diffuse_rgb = Eigen::Vector3f(1, 1, 1);
  top.texture = texture;
  Material side;
  side.name = "board_edge";
  side.diffuse_rgb = Eigen::Vector3f(0.8f, 0.8f, 0.8f);
  mesh.materials = {top, side};

  const float hx = static_cast<float>(half.x()), hy = static_cast<float>(half.y());
  const float h = static_cast<float>(o.thickness_m);
  // Adds a quad (counter-clockwise seen from outside) with its own four vertices.
  auto add_quad = [&mesh](const std::array<Eigen::Vector3f, 4>& v,
                          const std::array<Eigen::Vector2f, 4>& uv, int material) {
    const int base = static_cast<int>(mesh.vertices.size());
    for (int k = 0; k < 4; ++k) {
      mesh.vertices.push_back(v[k]);
      mesh.uvs.push_back(uv[k]);
    }
    mesh.triangles.emplace_back(base, base + 1, base + 2);
    mesh.triangles.emplace_back(base, base + 2, base + 3);
    mesh.triangle_materials.push_back(material);
    mesh.triangle_materials.push_back(material);
  };
  const std::array<Eigen::Vector2f, 4> no_uv = {Eigen::Vector2f(0, 0), Eigen::Vector2f(0, 0),
                                                Eigen::Vector2f(0, 0), Eigen::Vector2f(0, 0)};
  const Eigen::Vector3f p000(-hx, -hy, 0), p100(hx, -hy, 0), p110(hx, hy, 0), p010(-hx, hy, 0);
  const Eigen::Vector3f p001(-hx, -hy, h), p101(hx, -hy, h), p111(hx, hy, h), p011(-hx, hy, h);
  add_quad(
      {p001, p101, p111, p011},
      {Eigen::Vector2f(0, 0), Eigen::Vector2f(1, 0), Eigen::Vector2f(1, 1), Eigen::Vector2f(0, 1)},
      0);                                        // top (+z)
  add_quad({p000, p010, p110, p100}, no_uv, 1);  // bottom (-z)
  add_quad({p000, p100, p101, p001}, no_uv, 1);  // -y
  add_quad({p100, p110, p111, p101}, no_uv, 1);  // +x
  add_quad({p110, p010, p011, p111}, no_uv, 1);  // +y
  add_quad({p010, p000, p001, p011}, no_uv, 1);  // -x
  return model;
}

absl::StatusOr<std::unique_ptr<ScopedChessboardTarget>> ScopedChessboardTarget::Place(
    SimWorld* world, const geometry::RigidTransform& X_WO, const ChessboardTargetOptions& options) {
  DON_CHECK(world != nullptr);
  std::unique_ptr<ScopedChessboardTarget> target(
      new ScopedChessboardTarget(world, world->objects()));
  world->ClearObjects();
  absl::Status placed = world->AddObject(MakeChessboardTarget(options), X_WO).status();
  if (placed.ok()) placed = world->Commit();
  if (!placed.ok()) {
    (void)target->Remove();  // the world as it was; the placement's error is the news
    return placed;
  }
  target->X_WB_ = X_WO * ChessboardTargetX_OB(options);
  return target;
}

ScopedChessboardTarget::~ScopedChessboardTarget() { (void)Remove(); }

absl::Status ScopedChessboardTarget::Remove() {
  if (removed_) return absl::OkStatus();
  removed_ = true;
  world_->ClearObjects();
  // Added back in their order, so they get their instance ids again.
  for (const PlacedObject& object : set_aside_) {
    DON_RETURN_IF_ERROR(world_->AddObject(object.model, object.X_WO, object.deformation).status());
  }
  return world_->Commit();
}

}  // namespace don::sim
