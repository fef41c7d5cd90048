#include "core/training/canonical_frame.h"

#include <cmath>
#include <random>

#include "Eigen/Geometry"
#include "core/geometry/camera.h"
#include "core/geometry/rigid_transform.h"
#include "gtest/gtest.h"

namespace don::training {
namespace {

// A wedge on the table: length x width, its top rising from `low` to `high` along its length
// (a shoe is taller at the heel), turned by `yaw` about z and moved to `centre` (W, z up).
struct Wedge {
  double length, width, low, high, yaw;
  Eigen::Vector2d centre;

  Eigen::Vector3d ToW(const Eigen::Vector3d& p_local) const {
    const Eigen::Matrix3d R = Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix();
    return R * p_local + Eigen::Vector3d(centre.x(), centre.y(), 0);
  }
  double HeightAt(double x_local) const { return low + (high - low) * (x_local / length + 0.5); }
  // Points on its top, sides and ends.
  std::vector<Eigen::Vector3d> Points(int n, uint32_t seed) const {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<double> unit(-0.5, 0.5);
    std::vector<Eigen::Vector3d> points;
    for (int i = 0; i < n; ++i) {
      const double x = unit(rng) * length, y = unit(rng) * width;
      const double h = HeightAt(x);
      switch (i % 3) {
        case 0:
          points.push_back(ToW({x, y, h}));
          break;  // top
        case 1:
          points.push_back(ToW({x, (i % 2 ? 0.5 : -0.5) * width, (unit(rng) + 0.5) * h}));
          break;
        default: {  // an end
          const double end = (i % 2 ? 0.5 : -0.5) * length;
          points.push_back(ToW({end, y, (unit(rng) + 0.5) * HeightAt(end)}));
        }
      }
    }
    return points;
  }
};

TEST(CanonicalFrameTest, EstimatesTheLongAxisAndTheBox) {
  const Wedge wedge{0.30, 0.10, 0.02, 0.10, 0.7, {0.4, -0.1}};
  const CanonicalFrame frame = EstimateCanonicalFrame(wedge.Points(3000, 1)).value();
  const Eigen::Vector3d long_axis_W(std::cos(0.7), std::sin(0.7), 0);
  EXPECT_GT(std::abs(frame.R_KW.row(0).dot(long_axis_W)), 0.99);
  EXPECT_NEAR(frame.R_KW.row(2).dot(Eigen::Vector3d::UnitZ()), 1.0, 1e-12);
  EXPECT_NEAR(frame.extent.x(), 0.30, 0.01);
  EXPECT_NEAR(frame.extent.y(), 0.10, 0.01);
  EXPECT_NEAR(frame.extent.z(), 0.10, 0.01);
  EXPECT_NEAR((frame.origin_W - Eigen::Vector3d(0.4, -0.1, 0)).norm(), 0.0, 0.01);
  // The tall end's top is at |q_x| ~ 0.5, q_z ~ 1.
  const Eigen::Vector3d q = frame.Normalize(wedge.ToW({0.15, 0, 0.10}));
  EXPECT_NEAR(std::abs(q.x()), 0.5, 0.03);
  EXPECT_NEAR(q.z(), 1.0, 0.03);
}

TEST(CanonicalFrameTest, AlignmentPutsTheTallEndsOfTwoInstancesTogether) {
  const Wedge reference{0.30, 0.10, 0.02, 0.10, 0.7, {0.4, -0.1}};
  const auto reference_points = reference.Points(1500, 2);
  const CanonicalFrame reference_frame = EstimateCanonicalFrame(reference_points).value();
  // Another instance: other proportions, turned half a turn and more.
  for (const double yaw : {0.2, 2.0, 3.6, 5.0}) {
    const Wedge other{0.24, 0.12, 0.03, 0.14, yaw, {-0.2, 0.3}};
    const auto points = other.Points(1500, 3);
    const CanonicalFrame estimated = EstimateCanonicalFrame(points).value();
    double chamfer = -1;
    const CanonicalFrame aligned =
        AlignCanonicalFrame(estimated, points, reference_frame, reference_points, &chamfer);
    const double q_tall_reference = reference_frame.Normalize(reference.ToW({0.15, 0, 0.1})).x();
    const double q_tall_other = aligned.Normalize(other.ToW({0.12, 0, 0.14})).x();
    EXPECT_GT(q_tall_reference * q_tall_other, 0.2) << "yaw " << yaw;
    EXPECT_GE(chamfer, 0.0);
    EXPECT_LE(
        chamfer,
        NormalizedChamferDistance(estimated, points, reference_frame, reference_points) + 1e-12);
  }
}

// A flat plate (top face at `height`) seen from straight above, as a training frame.
FrameGeometry PlateFrame(const Wedge& plate, double height, cv::Mat* depth, cv::Mat* mask) {
  FrameGeometry frame;
  frame.camera = geometry::PinholeCamera::Carmine().Scaled(0.25);  // 160 x 120
  const Eigen::Vector3d target(plate.centre.x(), plate.centre.y(), 0);
  frame.X_WC =
      geometry::LookAt(target + Eigen::Vector3d(0, 0, 0.6), target, Eigen::Vector3d::UnitY());
  *depth = cv::Mat(frame.camera.height(), frame.camera.width(), CV_16UC1, cv::Scalar(0));
  *mask = cv::Mat(depth->size(), CV_8UC1, cv::Scalar(0));
  const Eigen::Matrix3d R =
      Eigen::AngleAxisd(plate.yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  for (int v = 0; v < depth->rows; ++v) {
    for (int u = 0; u < depth->cols; ++u) {
      const Eigen::Vector3d ray_W = frame.X_WC.linear() * frame.camera.Ray(Eigen::Vector2d(u, v));
      const Eigen::Vector3d eye = frame.X_WC.translation();
      const double t = (height - eye.z()) / ray_W.z();
      const Eigen::Vector3d hit = eye + t * ray_W;
      const Eigen::Vector3d local = R.transpose() * (hit - target);
      if (std::abs(local.x()) > plate.length / 2 || std::abs(local.y()) > plate.width / 2) continue;
      const double z_C = (frame.X_WC.inverse() * hit).z();
      depth->at<uint16_t>(v, u) = static_cast<uint16_t>(std::lround(z_C * 1000));
      mask->at<uint8_t>(v, u) = 1;
    }
  }
  frame.depth_mm = *depth;
  frame.mask = *mask;
  return frame;
}

TEST(CanonicalFrameTest, MatchesAcrossInstancesLandOnTheSamePlaceOfTheBox) {
  const Wedge small{0.20, 0.10, 0.02, 0.02, 0.0, {0.0, 0.0}};
  const Wedge large{0.30, 0.14, 0.03, 0.03, 1.2, {0.5, 0.2}};
  cv::Mat depth_a, mask_a, depth_b, mask_b;
  const FrameGeometry a = PlateFrame(small, 0.02, &depth_a, &mask_a);
  const FrameGeometry b = PlateFrame(large, 0.03, &depth_b, &mask_b);
  // Frames from each plate's visible top (what the robot's depth gives).
  const CanonicalFrame frame_a = EstimateCanonicalFrame(ObjectPointsW(a).value()).value();
  CanonicalFrame frame_b = EstimateCanonicalFrame(ObjectPointsW(b).value()).value();
  // Make B's axes point the way A's do (a rectangle has no preferred end to align by).
  const Eigen::Matrix3d R_ab = Eigen::AngleAxisd(1.2, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  for (int row = 0; row < 2; ++row) {
    if (frame_b.R_KW.row(row).dot(R_ab * frame_a.R_KW.row(row).transpose()) < 0)
      frame_b.R_KW.row(row) *= -1;
  }
  std::mt19937 rng(4);
  const Correspondences matches =
      FindCanonicalCorrespondences(a, frame_a, b, frame_b, 500, 0.05, &rng).value();
  ASSERT_GT(matches.size(), 300u);  // a plate's top is all visible in both
  const int width = a.depth_mm.cols;
  for (size_t i = 0; i < matches.size(); ++i) {
    const int ua = matches.flat_a[i] % width, va = matches.flat_a[i] / width;
    const int ub = matches.flat_b[i] % width, vb = matches.flat_b[i] / width;
    auto point = [](const FrameGeometry& f, int u, int v) {
      return Eigen::Vector3d(f.X_WC * f.camera.BackProject(Eigen::Vector2d(u, v),
                                                           f.depth_mm.at<uint16_t>(v, u) * 1e-3));
    };
    // In each plate's own (length, width) coordinates, as fractions: the same place.
    const Eigen::Vector3d local_a = point(a, ua, va) - Eigen::Vector3d(0, 0, 0);
    const Eigen::Vector3d local_b =
        R_ab.transpose() * (point(b, ub, vb) - Eigen::Vector3d(0.5, 0.2, 0));
    EXPECT_NEAR(local_a.x() / 0.20, local_b.x() / 0.30, 0.08) << i;
    EXPECT_NEAR(local_a.y() / 0.10, local_b.y() / 0.14, 0.08) << i;
  }
}

TEST(CanonicalFrameTest, BadInputIsInvalidArgument) {
  EXPECT_EQ(EstimateCanonicalFrame({Eigen::Vector3d::Zero()}).status().code(),
            absl::StatusCode::kInvalidArgument);
  std::vector<Eigen::Vector3d> points(20, Eigen::Vector3d::Zero());
  points[3].x() = std::nan("");
  EXPECT_EQ(EstimateCanonicalFrame(points).status().code(), absl::StatusCode::kInvalidArgument);
  const Wedge plate{0.20, 0.10, 0.02, 0.02, 0.0, {0.0, 0.0}};
  cv::Mat depth, mask;
  const FrameGeometry frame = PlateFrame(plate, 0.02, &depth, &mask);
  std::mt19937 rng(1);
  const CanonicalFrame canonical;
  EXPECT_EQ(FindCanonicalCorrespondences(frame, canonical, frame, canonical, 10, 0.0, &rng)
                .status()
                .code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(FindCanonicalCorrespondences(frame, canonical, frame, canonical, 0, 0.05, &rng)
                .status()
                .code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(ObjectPointsW(frame, 0).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace don::training
