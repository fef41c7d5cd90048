#pragma once
// Per-query outcomes of a correspondence method and the summary metrics over them.
//
// One query: a pixel u_a of frame A that sees the object-surface point s (in the object frame O,
// from the simulator's surface_O image), its ground-truth match u_b* in frame B, and the pixel û_b
// a method returned. Scored here:
//   pixel error   |û_b - u_b*| in full-resolution pixels;
//   3D error      |surface_O_B(û_b) - s| in metres, in O (so it compares points across scenes
//                 with different object poses; with a deformed object it is the distance on the
//                 undeformed model). NaN when û_b is not on the target object;
//   landing       target object, another object (multi-object scenes), or background.
// Summaries: median / mean pixel error, PCK@k, AUC of PCK over 1..max px, the CDF at a fraction of
// the image diagonal (paper Fig. 4), median / mean 3D error over on-object matches, the fraction
// of matches off the target object, and — over queries whose frame B shows other objects — the
// fraction that land on a wrong object.
// Plain value types; thread-compatible.

#include <opencv2/core.hpp>
#include <string>
#include <vector>

namespace don::eval {

enum class Landing { kTargetObject = 0, kOtherObject = 1, kBackground = 2 };

struct QueryOutcome {
  double error_px = 0;
  double error_3d_m = 0;  ///< NaN when the match is off the target object
  Landing landing = Landing::kBackground;
};

/// Scores one match. `instance_b` is frame B's CV_16UC1 instance image and `surface_O_b` its
/// CV_32FC3 surface points (same size); `target_instance` the object's id in B; `true_surface_O`
/// the point s seen at u_a; `true_pixel_b` u_b*; `found_pixel_b` û_b in B's full-resolution pixel
/// coordinates (rounded to the nearest pixel and clamped to the image to read B's images).
QueryOutcome ScoreMatch(const cv::Mat& instance_b, const cv::Mat& surface_O_b, int target_instance,
                        const cv::Vec3f& true_surface_O, const cv::Point2d& true_pixel_b,
                        const cv::Point2d& found_pixel_b);

/// All queries of one method.
struct MethodResult {
  std::string method;
  std::vector<double> errors_px;        ///< one per query, full-resolution pixels
  std::vector<double> errors_3d_m;      ///< one per query; NaN = off the target object
  std::vector<Landing> landings;        ///< one per query
  std::vector<bool> others_visible;     ///< one per query: frame B shows another object
  std::vector<double> fraction_closer;  ///< per query, where the method has a distance map

  void Add(const QueryOutcome& outcome, bool other_objects_visible);

  double Median() const;
  double Mean() const;
  double Pck(double k_px) const;
  double AucPck(double max_px = 100.0) const;  ///< mean of PCK@1..max_px (integer k)
  double FractionBelowNormalized(double fraction_of_diagonal, double diagonal_px) const;
  /// Fraction of queries with normalised error <= x, for plotting the CDF.
  double CdfNormalized(double x, double diagonal_px) const { return Pck(x * diagonal_px); }
  double Median3dM() const;            ///< over on-object matches; NaN if none
  double Mean3dM() const;              ///< over on-object matches; NaN if none
  double OffObjectFraction() const;    ///< matches not on the target object
  double WrongObjectFraction() const;  ///< over queries with others_visible; NaN if none
  double MeanFractionCloser() const;   ///< NaN if the method has no distance map
};

}  // namespace don::eval
