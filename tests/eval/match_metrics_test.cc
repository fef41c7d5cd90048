#include "core/eval/match_metrics.h"

#include <cmath>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace don::eval {
namespace {

// A 40x30 frame: object 1 on the left half, object 2 in the top-right quarter, table elsewhere;
// the surface point at (u, v) is (1 mm * u, 1 mm * v, 0) in O.
struct SyntheticFrame {
  cv::Mat instance{30, 40, CV_16UC1, cv::Scalar(0)};
  cv::Mat surface_O{30, 40, CV_32FC3, cv::Scalar::all(NAN)};
  SyntheticFrame() {
    for (int v = 0; v < 30; ++v) {
      for (int u = 0; u < 40; ++u) {
        const int id = u < 20 ? 1 : (v < 15 ? 2 : 0);
        instance.at<uint16_t>(v, u) = id;
        if (id) surface_O.at<cv::Vec3f>(v, u) = cv::Vec3f(0.001f * u, 0.001f * v, 0.f);
      }
    }
  }
};

TEST(ScoreMatchTest, ThreeDErrorIsTheSurfaceDistanceInTheObjectFrame) {
  SyntheticFrame b;
  const cv::Vec3f s(0.010f, 0.010f, 0.f);  // seen at (10, 10) in B
  const QueryOutcome exact = ScoreMatch(b.instance, b.surface_O, 1, s, {10, 10}, {10, 10});
  EXPECT_EQ(exact.landing, Landing::kTargetObject);
  EXPECT_DOUBLE_EQ(exact.error_px, 0);
  EXPECT_NEAR(exact.error_3d_m, 0, 1e-7);  // float surface points
  // 3-4-5: found at (13, 14) -> 5 px and 5 mm; a fractional pixel reads the nearest pixel.
  const QueryOutcome off = ScoreMatch(b.instance, b.surface_O, 1, s, {10, 10}, {12.6, 13.6});
  EXPECT_EQ(off.landing, Landing::kTargetObject);
  EXPECT_NEAR(off.error_px, std::hypot(2.6, 3.6), 1e-12);
  EXPECT_NEAR(off.error_3d_m, 0.005, 1e-6);
}

TEST(ScoreMatchTest, MatchesOffTheObjectHaveNoThreeDError) {
  SyntheticFrame b;
  const cv::Vec3f s(0.010f, 0.010f, 0.f);
  const QueryOutcome other = ScoreMatch(b.instance, b.surface_O, 1, s, {10, 10}, {30, 5});
  EXPECT_EQ(other.landing, Landing::kOtherObject);
  EXPECT_TRUE(std::isnan(other.error_3d_m));
  EXPECT_NEAR(other.error_px, std::hypot(20, 5), 1e-12);
  const QueryOutcome table = ScoreMatch(b.instance, b.surface_O, 1, s, {10, 10}, {30, 25});
  EXPECT_EQ(table.landing, Landing::kBackground);
  EXPECT_TRUE(std::isnan(table.error_3d_m));
  // The same pixel on object 2 is on target when object 2 is the target.
  EXPECT_EQ(ScoreMatch(b.instance, b.surface_O, 2, s, {10, 10}, {30, 5}).landing,
            Landing::kTargetObject);
  // Outside the image: clamped to the border pixel for the look-up, the pixel error is exact.
  const QueryOutcome outside = ScoreMatch(b.instance, b.surface_O, 1, s, {10, 10}, {-5, 10});
  EXPECT_EQ(outside.landing, Landing::kTargetObject);
  EXPECT_DOUBLE_EQ(outside.error_px, 15);
}

TEST(MethodResultTest, MetricsByHand) {
  MethodResult m;
  for (double e : {1.0, 2.0, 4.0, 8.0, 50.0}) m.Add({e, e / 1000.0, Landing::kTargetObject}, false);
  EXPECT_DOUBLE_EQ(m.Median(), 4);
  EXPECT_DOUBLE_EQ(m.Mean(), 13);
  EXPECT_DOUBLE_EQ(m.Pck(3), 0.4);
  EXPECT_DOUBLE_EQ(m.Pck(10), 0.8);
  // PCK@k for k = 1..100: 0.2 (k=1), 0.4 (2..3), 0.6 (4..7), 0.8 (8..49), 1.0 (50..100).
  const double auc = (0.2 * 1 + 0.4 * 2 + 0.6 * 4 + 0.8 * 42 + 1.0 * 51) / 100;
  EXPECT_NEAR(m.AucPck(), auc, 1e-12);
  EXPECT_DOUBLE_EQ(m.FractionBelowNormalized(0.05, 800), 0.8);  // 40 px
  EXPECT_DOUBLE_EQ(m.CdfNormalized(0.005, 800), 0.6);           // 4 px
  EXPECT_DOUBLE_EQ(m.CdfNormalized(0.0, 800), 0.0);
  EXPECT_NEAR(m.Median3dM(), 0.004, 1e-12);
  EXPECT_NEAR(m.Mean3dM(), 0.013, 1e-12);
  EXPECT_DOUBLE_EQ(m.OffObjectFraction(), 0);
  EXPECT_TRUE(std::isnan(m.WrongObjectFraction()));  // no frame showed another object
  EXPECT_TRUE(std::isnan(m.MeanFractionCloser()));
}

TEST(MethodResultTest, LandingFractionsAndThreeDErrorsSkipOffObjectMatches) {
  MethodResult m;
  m.Add({1, 0.002, Landing::kTargetObject}, true);
  m.Add({90, NAN, Landing::kOtherObject}, true);
  m.Add({70, NAN, Landing::kBackground}, true);
  m.Add({2, 0.006, Landing::kTargetObject}, true);
  m.Add({80, NAN, Landing::kBackground}, false);  // single-object frame: not eligible
  m.Add({3, 0.010, Landing::kTargetObject}, false);
  EXPECT_NEAR(m.Median3dM(), 0.006, 1e-12);
  EXPECT_NEAR(m.Mean3dM(), 0.006, 1e-12);
  EXPECT_DOUBLE_EQ(m.OffObjectFraction(), 3.0 / 6);
  EXPECT_DOUBLE_EQ(m.WrongObjectFraction(), 1.0 / 4);
  m.fraction_closer = {0.0, 0.5, 0.25};
  EXPECT_DOUBLE_EQ(m.MeanFractionCloser(), 0.25);
  MethodResult empty;
  EXPECT_TRUE(std::isnan(empty.Median()));
  EXPECT_TRUE(std::isnan(empty.Median3dM()));
  EXPECT_TRUE(std::isnan(empty.OffObjectFraction()));
}

}  // namespace
}  // namespace don::eval
