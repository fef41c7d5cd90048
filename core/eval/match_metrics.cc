#include "core/eval/match_metrics.h"

#include <algorithm>
#include <cmath>
#include <numeric>

#include "core/common/status_macros.h"

namespace don::eval {
namespace {

double MedianOf(std::vector<double> values) {
  if (values.empty()) return NAN;
  const size_t mid = values.size() / 2;
  std::nth_element(values.begin(), values.begin() + mid, values.end());
  return values[mid];
}

std::vector<double> Finite(const std::vector<double>& values) {
  std::vector<double> out;
  for (double v : values)
    if (std::isfinite(v)) out.push_back(v);
  return out;
}

}  // namespace

QueryOutcome ScoreMatch(const cv::Mat& instance_b, const cv::Mat& surface_O_b, int target_instance,
                        const cv::Vec3f& true_surface_O, const cv::Point2d& true_pixel_b,
                        const cv::Point2d& found_pixel_b) {
  DON_CHECK(instance_b.type() == CV_16UC1 && surface_O_b.type() == CV_32FC3 &&
            instance_b.size() == surface_O_b.size());
  QueryOutcome outcome;
  outcome.error_px = cv::norm(found_pixel_b - true_pixel_b);
  const int u = std::clamp(static_cast<int>(std::lround(found_pixel_b.x)), 0, instance_b.cols - 1);
  const int v = std::clamp(static_cast<int>(std::lround(found_pixel_b.y)), 0, instance_b.rows - 1);
  const int instance = instance_b.at<uint16_t>(v, u);
  if (instance == target_instance) {
    outcome.landing = Landing::kTargetObject;
    const cv::Vec3f d = surface_O_b.at<cv::Vec3f>(v, u) - true_surface_O;
    outcome.error_3d_m = std::sqrt(static_cast<double>(d.dot(d)));
  } else {
    outcome.landing = instance == 0 ? Landing::kBackground : Landing::kOtherObject;
    outcome.error_3d_m = NAN;
  }
  return outcome;
}

void MethodResult::Add(const QueryOutcome& outcome, bool other_objects_visible) {
  errors_px.push_back(outcome.error_px);
  errors_3d_m.push_back(outcome.error_3d_m);
  landings.push_back(outcome.landing);
  others_visible.push_back(other_objects_visible);
}

double MethodResult::Median() const { return MedianOf(errors_px); }

double MethodResult::Mean() const {
  if (errors_px.empty()) return NAN;
  return std::accumulate(errors_px.begin(), errors_px.end(), 0.0) / errors_px.size();
}

double MethodResult::Pck(double k_px) const {
  if (errors_px.empty()) return NAN;
  return static_cast<double>(std::count_if(errors_px.begin(), errors_px.end(),
                                           [&](double e) { return e <= k_px; })) /
         errors_px.size();
}

double MethodResult::AucPck(double max_px) const {
  double sum = 0;
  const int steps = static_cast<int>(max_px);
  for (int k = 1; k <= steps; ++k) sum += Pck(k);
  return sum / steps;
}

double MethodResult::FractionBelowNormalized(double fraction, double diagonal_px) const {
  return Pck(fraction * diagonal_px);
}

double MethodResult::Median3dM() const { return MedianOf(Finite(errors_3d_m)); }

double MethodResult::Mean3dM() const {
  const std::vector<double> finite = Finite(errors_3d_m);
  if (finite.empty()) return NAN;
  return std::accumulate(finite.begin(), finite.end(), 0.0) / finite.size();
}

double MethodResult::OffObjectFraction() const {
  if (landings.empty()) return NAN;
  return static_cast<double>(std::count_if(landings.begin(), landings.end(),
                                           [](Landing l) { return l != Landing::kTargetObject; })) /
         landings.size();
}

double MethodResult::WrongObjectFraction() const {
  int eligible = 0, wrong = 0;
  for (size_t i = 0; i < landings.size() && i < others_visible.size(); ++i) {
    if (!others_visible[i]) continue;
    ++eligible;
    wrong += landings[i] == Landing::kOtherObject;
  }
  return eligible == 0 ? NAN : static_cast<double>(wrong) / eligible;
}

double MethodResult::MeanFractionCloser() const {
  if (fraction_closer.empty()) return NAN;
  return std::accumulate(fraction_closer.begin(), fraction_closer.end(), 0.0) /
         fraction_closer.size();
}

}  // namespace don::eval
