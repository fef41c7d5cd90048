#include "core/grasp/multi_view_vote.h"

#include <cmath>
#include <limits>

#include "gtest/gtest.h"

namespace don::grasp {
namespace {

using geometry::PinholeCamera;
using geometry::RigidTransform;

constexpr double kThreshold = 0.5;
constexpr double kScale = 0.25;  // cost-map cells per image pixel

// Cameras 0.5 m from the origin, 50 degrees up (by default), looking at it from the given
// azimuths; the world is the plane z = 0, seen from above or, from below, its underside.
class MultiViewVoteTest : public ::testing::Test {
 protected:
  PinholeCamera camera_ = PinholeCamera::Carmine().Scaled(0.5);  // 320 x 240

  VoteView View(double azimuth_deg, double elevation_deg = 50) const {
    const double a = azimuth_deg * M_PI / 180, e = elevation_deg * M_PI / 180;
    VoteView view;
    view.X_WC = geometry::LookAt(
        0.5 * Eigen::Vector3d(std::cos(a) * std::cos(e), std::sin(a) * std::cos(e), std::sin(e)),
        Eigen::Vector3d::Zero());
    view.depth_mm = cv::Mat(camera_.height(), camera_.width(), CV_16UC1, cv::Scalar(0));
    for (int v = 0; v < camera_.height(); ++v) {
      for (int u = 0; u < camera_.width(); ++u) {
        const Eigen::Vector3d ray_W = view.X_WC.linear() * camera_.Ray(Eigen::Vector2d(u, v));
        const double s = -view.X_WC.translation().z() / ray_W.z();  // ray_C.z = 1: s = depth
        if (s > 0) view.depth_mm.at<uint16_t>(v, u) = static_cast<uint16_t>(std::lround(s * 1e3));
      }
    }
    view.cost_map = cv::Mat(std::lround(camera_.height() * kScale),
                            std::lround(camera_.width() * kScale), CV_32FC1, cv::Scalar(1.0));
    view.cost_map_scale = kScale;
    return view;
  }

  Eigen::Vector2d Pixel(const VoteView& view, const Eigen::Vector3d& p_W) const {
    return camera_.Project(view.X_WC.inverse() * p_W);
  }

  // A dip in the view's cost map to `cost` at p_W's projection (a 2-cell Gaussian).
  void Dip(VoteView& view, const Eigen::Vector3d& p_W, double cost) const {
    const Eigen::Vector2d c = (Pixel(view, p_W).array() + 0.5) * kScale - 0.5;
    for (int y = 0; y < view.cost_map.rows; ++y) {
      for (int x = 0; x < view.cost_map.cols; ++x) {
        const double r2 = (Eigen::Vector2d(x, y) - c).squaredNorm();
        float& value = view.cost_map.at<float>(y, x);
        value = std::min<float>(value, cost + (1 - cost) * (1 - std::exp(-r2 / 8.0)));
      }
    }
  }

  // Four views: 0 and 1 match the decoy best (0.1) and the target less well (0.3); 2 and 3 see
  // the decoy as unlike (no dip) and the target at 0.2. Votes: target 0.2 + 0.2 + 0.3 + 0.3,
  // decoy 0.4 + 0.4 (and 0 from views 2 and 3, which see it).
  std::vector<VoteView> DecoyedViews() const {
    std::vector<VoteView> views = {View(0), View(90), View(180), View(270)};
    for (int i = 0; i < 2; ++i) {
      Dip(views[i], decoy_W_, 0.1);
      Dip(views[i], target_W_, 0.3);
    }
    for (int i = 2; i < 4; ++i) Dip(views[i], target_W_, 0.2);
    return views;
  }

  const Eigen::Vector3d target_W_{0.03, 0.02, 0.0};
  const Eigen::Vector3d decoy_W_{-0.05, -0.04, 0.0};
};

TEST_F(MultiViewVoteTest, PicksThePointEveryViewFindsGoodOverOneTwoViewsFindBest) {
  std::vector<VoteView> views = DecoyedViews();
  auto vote = VoteForPoint(views, camera_, kThreshold, {}, {});
  ASSERT_TRUE(vote.ok()) << vote.status();
  EXPECT_LT((vote->best.p_W - target_W_).norm(), 0.01) << vote->best.p_W.transpose();
  EXPECT_EQ(vote->best.voting_views, 4);
  // The mean over the 4 views that see it: 1.0 / 4 at the dips' centres, less between cells.
  EXPECT_GT(vote->best.score, 0.85 / 4);
  EXPECT_LT(vote->best.score, 1.0 / 4 + 1e-6);
  EXPECT_EQ(vote->best.supporting_views, 2);  // views 2 and 3: their own best is the target
  EXPECT_EQ(vote->candidates, 6);             // two minima in views 0, 1; one in 2, 3
  for (size_t i = 0; i < views.size(); ++i) {
    ASSERT_TRUE(vote->uv[i].has_value()) << i;
    // Cell precision: a cell is 4 pixels.
    EXPECT_LT((*vote->uv[i] - Pixel(views[i], target_W_)).norm(), 4.0) << i;
    EXPECT_LT(vote->cost[i], 0.35) << i;
  }
}

TEST_F(MultiViewVoteTest, ExcludedPointsAreNotCandidates) {
  const std::vector<VoteView> views = DecoyedViews();
  // The target excluded: the decoy wins, supported by views 0 and 1 (their own best).
  auto vote = VoteForPoint(views, camera_, kThreshold, {}, {}, {target_W_}, 0.03);
  ASSERT_TRUE(vote.ok()) << vote.status();
  EXPECT_LT((vote->best.p_W - decoy_W_).norm(), 0.01) << vote->best.p_W.transpose();
  EXPECT_EQ(vote->best.supporting_views, 2);
  EXPECT_EQ(vote->candidates, 2);  // views 0 and 1's decoy minima
  // Both excluded: nothing is left.
  vote = VoteForPoint(views, camera_, kThreshold, {}, {}, {target_W_, decoy_W_}, 0.03);
  EXPECT_EQ(vote.status().code(), absl::StatusCode::kNotFound);
  EXPECT_NE(vote.status().message().find("already tried"), std::string::npos) << vote.status();
  // A radius smaller than the candidates' offset from the point excludes nothing.
  vote = VoteForPoint(views, camera_, kThreshold, {}, {}, {target_W_}, 0.0);
  ASSERT_TRUE(vote.ok()) << vote.status();
  EXPECT_LT((vote->best.p_W - target_W_).norm(), 0.01);
  EXPECT_EQ(VoteForPoint(views, camera_, kThreshold, {}, {}, {target_W_}, -0.01).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST_F(MultiViewVoteTest, TheSumOfVotesPicksTheSamePoint) {
  const std::vector<VoteView> views = DecoyedViews();
  MultiViewVoteOptions options;
  options.mean_score = false;
  auto vote = VoteForPoint(views, camera_, kThreshold, {}, options);
  ASSERT_TRUE(vote.ok()) << vote.status();
  EXPECT_LT((vote->best.p_W - target_W_).norm(), 0.01);
  EXPECT_GT(vote->best.score, 0.85);
  EXPECT_LT(vote->best.score, 1.0 + 1e-6);
}

TEST_F(MultiViewVoteTest, AViewOfTheSurfacesBackDoesNotVote) {
  // Two views from above and one from below the table plane, which sees its underside at the
  // target's place and matches there best of all (as a view of a shoe's heel collar from the
  // front sees its inside).
  std::vector<VoteView> views = {View(0), View(90), View(180, -50)};
  for (VoteView& view : views) Dip(view, target_W_, 0.2);
  auto vote = VoteForPoint(views, camera_, kThreshold, {}, {});
  ASSERT_TRUE(vote.ok()) << vote.status();
  EXPECT_LT((vote->best.p_W - target_W_).norm(), 0.01);
  EXPECT_EQ(vote->best.voting_views, 2);
  EXPECT_FALSE(vote->uv[2].has_value());
  MultiViewVoteOptions all_faces;
  all_faces.skip_back_faces = false;
  vote = VoteForPoint(views, camera_, kThreshold, {}, all_faces);
  ASSERT_TRUE(vote.ok()) << vote.status();
  EXPECT_EQ(vote->best.voting_views, 3);
  EXPECT_TRUE(vote->uv[2].has_value());
}

TEST_F(MultiViewVoteTest, TakesTheViewsOwnSubpixelMatchWhenItIsNearTheWinner) {
  std::vector<VoteView> views = {View(0), View(120)};
  for (VoteView& view : views) Dip(view, target_W_, 0.2);
  const Eigen::Vector2d own = Pixel(views[0], target_W_) + Eigen::Vector2d(0.3, -0.2);
  views[0].best_uv = own;
  views[1].best_uv = Pixel(views[1], target_W_) + Eigen::Vector2d(40, 0);  // elsewhere
  auto vote = VoteForPoint(views, camera_, kThreshold, {}, {});
  ASSERT_TRUE(vote.ok()) << vote.status();
  ASSERT_TRUE(vote->uv[0] && vote->uv[1]);
  EXPECT_EQ(*vote->uv[0], own);
  EXPECT_LT((*vote->uv[1] - Pixel(views[1], target_W_)).norm(), 4.0);
}

TEST_F(MultiViewVoteTest, AHiddenPointGetsNoVote) {
  std::vector<VoteView> views = {View(0), View(90), View(180)};
  for (VoteView& view : views) Dip(view, target_W_, 0.2);
  // Something 10 cm in front of the target in view 2's depth.
  const Eigen::Vector2d uv = Pixel(views[2], target_W_);
  const cv::Rect box(static_cast<int>(uv.x()) - 6, static_cast<int>(uv.y()) - 6, 13, 13);
  cv::Mat patch = views[2].depth_mm(box);
  patch -= cv::Scalar(100);
  auto vote = VoteForPoint(views, camera_, kThreshold, {}, {});
  ASSERT_TRUE(vote.ok()) << vote.status();
  EXPECT_LT((vote->best.p_W - target_W_).norm(), 0.01);
  EXPECT_EQ(vote->best.voting_views, 2);
  EXPECT_FALSE(vote->uv[2].has_value());
  EXPECT_TRUE(std::isinf(vote->cost[2]));
}

TEST_F(MultiViewVoteTest, NotFoundWhenNothingIsUnderTheThreshold) {
  std::vector<VoteView> views = {View(0), View(90)};
  for (VoteView& view : views) Dip(view, target_W_, 0.7);
  auto vote = VoteForPoint(views, camera_, kThreshold, {}, {});
  EXPECT_EQ(vote.status().code(), absl::StatusCode::kNotFound) << vote.status();
  // An unsearched view (no cost map) takes no part.
  views[0].cost_map = cv::Mat();
  Dip(views[1], target_W_, 0.2);
  vote = VoteForPoint(views, camera_, kThreshold, {}, {});
  ASSERT_TRUE(vote.ok()) << vote.status();
  EXPECT_EQ(vote->best.voting_views, 1);
}

TEST_F(MultiViewVoteTest, RejectsBadInput) {
  std::vector<VoteView> views = {View(0)};
  Dip(views[0], target_W_, 0.2);
  EXPECT_EQ(VoteForPoint(views, camera_, 0.0, {}, {}).status().code(),
            absl::StatusCode::kInvalidArgument);
  MultiViewVoteOptions bad;
  bad.candidates_per_view = 0;
  EXPECT_EQ(VoteForPoint(views, camera_, kThreshold, {}, bad).status().code(),
            absl::StatusCode::kInvalidArgument);
  bad = MultiViewVoteOptions();
  bad.normal_offset_px = 0;
  EXPECT_EQ(VoteForPoint(views, camera_, kThreshold, {}, bad).status().code(),
            absl::StatusCode::kInvalidArgument);
  std::vector<VoteView> wrong_depth = views;
  wrong_depth[0].depth_mm = cv::Mat(10, 10, CV_16UC1, cv::Scalar(500));
  auto status = VoteForPoint(wrong_depth, camera_, kThreshold, {}, {}).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(status.message().find("depth"), std::string::npos) << status;
  std::vector<VoteView> wrong_cost = views;
  wrong_cost[0].cost_map = cv::Mat(60, 80, CV_8UC1, cv::Scalar(0));
  EXPECT_EQ(VoteForPoint(wrong_cost, camera_, kThreshold, {}, {}).status().code(),
            absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace don::grasp
