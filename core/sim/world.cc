#include "core/sim/world.h"

#include <cmath>
#include <fstream>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/common/status_macros.h"
#include "opencv2/imgproc.hpp"

namespace don::sim {

cv::Mat MakeTableTexture(int size_px, uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> unit(0.f, 1.f);
  // Wood grain: rings of a slowly warped coordinate, plus fine noise and a few darker knots and
  // scratches, so that the table has texture for fusion and feature baselines.
  cv::Mat low_noise(16, 16, CV_32F), noise(size_px, size_px, CV_32F);
  // The warp's own generator in OpenCV's default state: the values a fresh thread's
  // cv::theRNG() gave here before, when the texture depended on what the calling thread had
  // drawn (a server test's world differed from `don grasp`'s).
  cv::RNG warp_rng;
  warp_rng.fill(low_noise, cv::RNG::UNIFORM, 0.f, 1.f);
  cv::Mat warp;
  cv::resize(low_noise, warp, cv::Size(size_px, size_px), 0, 0, cv::INTER_CUBIC);
  cv::theRNG().state = seed;
  cv::randn(noise, 0.f, 1.f);
  cv::GaussianBlur(noise, noise, cv::Size(0, 0), 1.2, 6.0);
  const float frequency = 18.f + 10.f * unit(rng);
  const cv::Vec3f light(200, 160, 115), dark(140, 95, 60);
  cv::Mat texture(size_px, size_px, CV_8UC3);
  for (int r = 0; r < size_px; ++r) {
    for (int c = 0; c < size_px; ++c) {
      const float y = static_cast<float>(r) / size_px;
      const float w = warp.at<float>(r, c);
      float grain = 0.5f + 0.5f * std::sin(2.f * static_cast<float>(M_PI) *
                                           (frequency * y + 3.f * w));
      grain = std::pow(grain, 3.f);
      const float n = noise.at<float>(r, c);
      cv::Vec3f colour = light * (1.f - grain) + dark * grain;
      colour *= 1.f + 0.08f * n;
      texture.at<cv::Vec3b>(r, c) = cv::Vec3b(cv::saturate_cast<uint8_t>(colour[0]),
                                              cv::saturate_cast<uint8_t>(colour[1]),
                                              cv::saturate_cast<uint8_t>(colour[2]));
    }
  }
  for (int k = 0; k < 12; ++k) {  // knots and marks
    const cv::Point centre(static_cast<int>(unit(rng) * size_px),
                           static_cast<int>(unit(rng) * size_px));
    const int radius = 3 + static_cast<int>(unit(rng) * size_px / 60);
    cv::ellipse(texture, centre, cv::Size(radius * 2, radius), 0, 0, 360,
                cv::Scalar(110, 70, 45), -1, cv::LINE_AA);
  }
  for (int k = 0; k < 25; ++k) {
    const cv::Point a(static_cast<int>(unit(rng) * size_px), static_cast<int>(unit(rng) * size_px));
    const cv::Point b = a + cv::Point(static_cast<int>((unit(rng) - 0.5f) * size_px / 8),
                                      static_cast<int>((unit(rng) - 0.5f) * size_px / 8));
    cv::line(texture, a, b, cv::Scalar(225, 195, 150), 1, cv::LINE_AA);
  }
  return texture;
}

SimWorld::SimWorld(const WorldOptions& options) : options_(options) {}

absl::StatusOr<std::unique_ptr<SimWorld>> SimWorld::Create(const WorldOptions& options) {
  if (options.table_length_x_m <= 0 || options.table_length_y_m <= 0) {
    return absl::InvalidArgumentError("table size must be positive");
  }
  std::unique_ptr<SimWorld> world(new SimWorld(options));
  auto table = std::make_shared<TriangleMesh>();
  const double hx = options.table_length_x_m / 2, hy = options.table_length_y_m / 2;
  const Eigen::Vector3d c = options.table_centre_W;
  // Table top at z = 0, texture tiled every 0.35 m (uvs repeat).
  const float tiles_x = static_cast<float>(options.table_length_x_m / 0.35);
  const float tiles_y = static_cast<float>(options.table_length_y_m / 0.35);
  table->vertices = {Eigen::Vector3f(c.x() - hx, c.y() - hy, 0),
                     Eigen::Vector3f(c.x() + hx, c.y() - hy, 0),
                     Eigen::Vector3f(c.x() + hx, c.y() + hy, 0),
                     Eigen::Vector3f(c.x() - hx, c.y() + hy, 0)};
  table->uvs = {Eigen::Vector2f(0, 0), Eigen::Vector2f(tiles_x, 0),
                Eigen::Vector2f(tiles_x, tiles_y), Eigen::Vector2f(0, tiles_y)};
  table->triangles = {Eigen::Vector3i(0, 1, 2), Eigen::Vector3i(0, 2, 3)};
  table->triangle_materials = {0, 0};
  Material wood;
  wood.name = "table";
  wood.diffuse_rgb = Eigen::Vector3f(1, 1, 1);
  wood.texture = std::make_shared<cv::Mat>(MakeTableTexture(512, options.table_texture_seed));
  table->materials = {wood};
  world->table_mesh_ = table;
  return world;
}

absl::StatusOr<int> SimWorld::AddObject(std::shared_ptr<const ObjectModel> model,
                                        const geometry::RigidTransform& X_WO,
                                        const Deformation& deformation) {
  if (!model || model->mesh.triangles.empty()) {
    return absl::InvalidArgumentError("object model is empty");
  }
  if (std::abs(X_WO.translation().z()) > 1e-6) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "object '%s' must rest on the table (z = 0), got z = %g m", model->name,
        X_WO.translation().z()));
  }
  PlacedObject object;
  object.instance_id = static_cast<int>(objects_.size()) + 1;
  object.model = std::move(model);
  object.X_WO = X_WO;
  object.deformation = deformation;
  objects_.push_back(std::move(object));
  renderer_.reset();
  return objects_.back().instance_id;
}

absl::Status SimWorld::PlaceRandomly(
    const std::vector<std::shared_ptr<const ObjectModel>>& models, double deformation_strength,
    std::mt19937* rng) {
  ClearObjects();
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  std::vector<std::pair<Eigen::Vector2d, double>> placed;  // centre, radius
  for (const auto& model : models) {
    if (!model) return absl::InvalidArgumentError("null object model");
    const Eigen::Vector3f size = model->mesh.Bounds().sizes();
    const double radius = 0.5 * std::hypot(size.x(), size.y());
    const double length = std::max(size.x(), size.y());
    bool ok = false;
    for (int attempt = 0; attempt < 200 && !ok; ++attempt) {
      const double half = models.size() == 1 ? 0.05 : options_.workspace_half_size_m;
      const Eigen::Vector2d centre =
          options_.table_centre_W.head<2>() + Eigen::Vector2d(unit(*rng), unit(*rng)) * half;
      ok = true;
      for (const auto& [other, other_radius] : placed) {
        if ((other - centre).norm() < radius + other_radius + 0.01) ok = false;
      }
      if (!ok) continue;
      geometry::RigidTransform X_WO = geometry::RigidTransform::Identity();
      X_WO.rotate(Eigen::AngleAxisd(M_PI * unit(*rng), Eigen::Vector3d::UnitZ()));
      X_WO.translation() = Eigen::Vector3d(centre.x(), centre.y(), 0.0);
      const Deformation deformation = Deformation::Random(deformation_strength, length, rng);
      DON_RETURN_IF_ERROR(AddObject(model, X_WO, deformation).status());
      placed.emplace_back(centre, radius);
    }
    if (!ok) {
      return absl::ResourceExhaustedError(absl::StrFormat(
          "cannot place '%s' without overlap: %d objects do not fit the %.2f m workspace",
          model->name, static_cast<int>(models.size()), 2 * options_.workspace_half_size_m));
    }
  }
  return absl::OkStatus();
}

Lighting SimWorld::RandomLighting(std::mt19937* rng) {
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  Lighting lighting;
  const double azimuth = 2 * M_PI * unit(*rng);
  const double from_vertical = (60.0 * M_PI / 180.0) * std::sqrt(unit(*rng));
  lighting.direction_to_light_W =
      Eigen::Vector3d(std::sin(from_vertical) * std::cos(azimuth),
                      std::sin(from_vertical) * std::sin(azimuth), std::cos(from_vertical));
  lighting.intensity = 0.55 + 0.45 * unit(*rng);
  lighting.ambient = 0.2 + 0.25 * unit(*rng);
  lighting.colour = Eigen::Vector3d(1.0, 0.95 + 0.1 * unit(*rng), 0.9 + 0.15 * unit(*rng));
  lighting.colour /= lighting.colour.maxCoeff();
  return lighting;
}

std::vector<Eigen::Vector3f> SimWorld::ObjectVertices_W(const PlacedObject& object) const {
  std::vector<Eigen::Vector3f> vertices =
      Deform(object.model->mesh.vertices, object.model->mesh.Bounds(), object.deformation);
  const Eigen::Isometry3f X_WO = object.X_WO.cast<float>();
  for (auto& v : vertices) v = X_WO * v;
  return vertices;
}

absl::Status SimWorld::Commit() {
  std::vector<RenderInstance> instances;
  instances.push_back({0, table_mesh_, table_mesh_->vertices});
  for (const PlacedObject& object : objects_) {
    auto mesh = std::shared_ptr<const TriangleMesh>(object.model, &object.model->mesh);
    instances.push_back({object.instance_id, mesh, ObjectVertices_W(object)});
  }
  DON_ASSIGN_OR_RETURN(renderer_, Renderer::Create(std::move(instances)));
  return absl::OkStatus();
}

absl::StatusOr<RenderOutput> SimWorld::Render(const geometry::PinholeCamera& camera,
                                              const geometry::RigidTransform& X_WC) const {
  RenderOutput output;
  DON_RETURN_IF_ERROR(RenderInto(camera, X_WC, &output));
  return output;
}

absl::Status SimWorld::RenderInto(const geometry::PinholeCamera& camera,
                                  const geometry::RigidTransform& X_WC,
                                  RenderOutput* output) const {
  if (!renderer_) {
    return absl::FailedPreconditionError("world changed since the last Commit()");
  }
  return renderer_->RenderInto(camera, X_WC, lighting_, output);
}

Renderer::Hit SimWorld::CastRay(const Eigen::Vector3d& origin_W,
                                const Eigen::Vector3d& direction_W) const {
  DON_CHECK(renderer_ != nullptr);
  return renderer_->CastRay(origin_W, direction_W);
}

absl::Status SimWorld::WriteDescription(const std::filesystem::path& path) const {
  std::error_code error;
  std::filesystem::create_directories(path.parent_path(), error);
  std::ofstream out(path);
  if (!out) return absl::PermissionDeniedError(absl::StrCat("cannot write ", path.string()));
  out << "# Simulator ground truth: never read by training.\n";
  const Lighting& l = lighting_;
  out << absl::StrFormat(
      "lighting: {direction_to_light_W: [%.6f, %.6f, %.6f], intensity: %.4f, ambient: %.4f, "
      "colour: [%.4f, %.4f, %.4f]}\n",
      l.direction_to_light_W.x(), l.direction_to_light_W.y(), l.direction_to_light_W.z(),
      l.intensity, l.ambient, l.colour.x(), l.colour.y(), l.colour.z());
  out << "objects:\n";
  for (const PlacedObject& object : objects_) {
    const auto q = geometry::QuaternionWxyz(object.X_WO);
    const Eigen::Vector3d t = object.X_WO.translation();
    out << absl::StrFormat(
        "  - {instance_id: %d, name: %s, category: %s, X_WO: {quaternion: {w: %.9f, x: %.9f, "
        "y: %.9f, z: %.9f}, translation: {x: %.9f, y: %.9f, z: %.9f}}, deformation: {squash: "
        "%.6f, twist_rad: %.6f, bend_curvature_per_m: %.6f}}\n",
        object.instance_id, object.model->name, object.model->category, q[0], q[1], q[2], q[3],
        t.x(), t.y(), t.z(), object.deformation.squash, object.deformation.twist_rad,
        object.deformation.bend_curvature_per_m);
  }
  if (!out) return absl::DataLossError(absl::StrCat("failed writing ", path.string()));
  return absl::OkStatus();
}

}  // namespace don::sim
