#include "core/calib/intrinsics.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "core/common/status_macros.h"
#include "opencv2/calib3d.hpp"
#include "opencv2/core/eigen.hpp"
#include "opencv2/imgcodecs.hpp"

namespace don::calib {
namespace {

geometry::RigidTransform PoseFromRodrigues(const cv::Mat& rvec, const cv::Mat& tvec) {
  cv::Mat R;
  cv::Rodrigues(rvec, R);
  Eigen::Matrix3d R_eigen;
  cv::cv2eigen(R, R_eigen);
  geometry::RigidTransform X = geometry::RigidTransform::Identity();
  X.linear() = R_eigen;
  X.translation() = Eigen::Vector3d(tvec.at<double>(0), tvec.at<double>(1), tvec.at<double>(2));
  return X;
}

struct CalibrationRun {
  cv::Mat K, distortion;
  double rms_px = 0;
  std::vector<double> view_rms_px;  // per used view
  std::vector<geometry::RigidTransform> X_CB;
};

// One calibrateCamera call on the views listed in `used` (indices into `views`).
CalibrationRun Calibrate(const std::vector<IntrinsicsView>& views, const std::vector<int>& used,
                         const std::vector<cv::Point3f>& object, cv::Size size,
                         const IntrinsicsOptions& options) {
  std::vector<std::vector<cv::Point3f>> object_points(used.size(), object);
  std::vector<std::vector<cv::Point2f>> image_points;
  for (int i : used) {
    std::vector<cv::Point2f> points;
    for (const Eigen::Vector2d& c : views[i].detection.corners_px)
      points.emplace_back(static_cast<float>(c.x()), static_cast<float>(c.y()));
    image_points.push_back(std::move(points));
  }
  CalibrationRun run;
  std::vector<cv::Mat> rvecs, tvecs;
  const int flags = options.estimate_k3 ? 0 : cv::CALIB_FIX_K3;
  run.rms_px = cv::calibrateCamera(
      object_points, image_points, size, run.K, run.distortion, rvecs, tvecs, flags,
      cv::TermCriteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 100, 1e-12));
  for (size_t v = 0; v < used.size(); ++v) {
    std::vector<cv::Point2f> projected;
    cv::projectPoints(object, rvecs[v], tvecs[v], run.K, run.distortion, projected);
    double sum = 0;
    for (size_t k = 0; k < projected.size(); ++k) {
      const cv::Point2f d = projected[k] - image_points[v][k];
      sum += d.dot(d);
    }
    run.view_rms_px.push_back(std::sqrt(sum / projected.size()));
    run.X_CB.push_back(PoseFromRodrigues(rvecs[v], tvecs[v]));
  }
  return run;
}

double Median(std::vector<double> values) {
  std::sort(values.begin(), values.end());
  const size_t n = values.size();
  return n % 2 ? values[n / 2] : 0.5 * (values[n / 2 - 1] + values[n / 2]);
}

// RMS of one view against a fixed camera (for rejected views): PnP, then reprojection.
void EvaluateRejected(const IntrinsicsView& view, const std::vector<cv::Point3f>& object,
                      const cv::Mat& K, const cv::Mat& distortion, IntrinsicsViewReport* report) {
  std::vector<cv::Point2f> points;
  for (const Eigen::Vector2d& c : view.detection.corners_px)
    points.emplace_back(static_cast<float>(c.x()), static_cast<float>(c.y()));
  cv::Mat rvec, tvec;
  if (!cv::solvePnP(object, points, K, distortion, rvec, tvec)) return;
  std::vector<cv::Point2f> projected;
  cv::projectPoints(object, rvec, tvec, K, distortion, projected);
  double sum = 0;
  for (size_t k = 0; k < projected.size(); ++k) {
    const cv::Point2f d = projected[k] - points[k];
    sum += d.dot(d);
  }
  report->rms_px = std::sqrt(sum / projected.size());
  report->X_CB = PoseFromRodrigues(rvec, tvec);
}

}  // namespace

absl::StatusOr<IntrinsicsReport> CalibrateIntrinsics(const std::vector<IntrinsicsView>& views,
                                                     int width, int height,
                                                     const IntrinsicsOptions& options) {
  DON_RETURN_IF_ERROR(options.board.Validate());
  if (width <= 0 || height <= 0) {
    return absl::InvalidArgumentError(
        absl::StrFormat("image size %d x %d must be positive", width, height));
  }
  if (options.min_views < 3) {
    return absl::InvalidArgumentError(
        absl::StrFormat("min_views %d: intrinsics need at least 3 views", options.min_views));
  }
  if (static_cast<int>(views.size()) < options.min_views) {
    return absl::InvalidArgumentError(
        absl::StrFormat("%d chessboard views given; intrinsic calibration needs at least %d",
                        static_cast<int>(views.size()), options.min_views));
  }
  for (const IntrinsicsView& view : views) {
    if (static_cast<int>(view.detection.corners_px.size()) != options.board.num_corners()) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "view '%s' has %d corners; the %d x %d board has %d", view.name,
          static_cast<int>(view.detection.corners_px.size()), options.board.inner_cols,
          options.board.inner_rows, options.board.num_corners()));
    }
  }
  std::vector<cv::Point3f> object;
  for (const Eigen::Vector3d& p : options.board.CornerPoints_B())
    object.emplace_back(static_cast<float>(p.x()), static_cast<float>(p.y()), 0.f);

  std::vector<int> used(views.size());
  for (size_t i = 0; i < views.size(); ++i) used[i] = static_cast<int>(i);
  std::vector<int> rejected;
  CalibrationRun run;
  try {
    run = Calibrate(views, used, object, cv::Size(width, height), options);
    while (static_cast<int>(rejected.size()) < options.max_rejected_views &&
           static_cast<int>(used.size()) > options.min_views) {
      const double median = Median(run.view_rms_px);
      const auto worst = std::max_element(run.view_rms_px.begin(), run.view_rms_px.end());
      if (*worst <= options.reject_factor * median || *worst <= options.reject_min_px) break;
      const size_t k = worst - run.view_rms_px.begin();
      rejected.push_back(used[k]);
      used.erase(used.begin() + k);
      run = Calibrate(views, used, object, cv::Size(width, height), options);
    }
  } catch (const cv::Exception& e) {
    return absl::InternalError(absl::StrCat("OpenCV calibrateCamera failed: ", e.what()));
  }

  geometry::PinholeCamera::Options camera;
  camera.fx = run.K.at<double>(0, 0);
  camera.fy = run.K.at<double>(1, 1);
  camera.cx = run.K.at<double>(0, 2);
  camera.cy = run.K.at<double>(1, 2);
  camera.width = width;
  camera.height = height;
  const cv::Mat d = run.distortion.reshape(1, 1);
  camera.distortion = {d.at<double>(0), d.at<double>(1), d.at<double>(2), d.at<double>(3),
                       d.cols > 4 ? d.at<double>(4) : 0.0};
  IntrinsicsReport report;
  DON_ASSIGN_OR_RETURN(report.camera, geometry::PinholeCamera::Create(camera));
  report.rms_px = run.rms_px;
  report.num_views_used = static_cast<int>(used.size());
  report.views.resize(views.size());
  for (size_t i = 0; i < views.size(); ++i) {
    report.views[i].name = views[i].name;
    report.views[i].board_found = true;
  }
  for (size_t k = 0; k < used.size(); ++k) {
    report.views[used[k]].rms_px = run.view_rms_px[k];
    report.views[used[k]].X_CB = run.X_CB[k];
  }
  for (int i : rejected) {
    report.views[i].rejected = true;
    EvaluateRejected(views[i], object, run.K, run.distortion, &report.views[i]);
  }
  return report;
}

absl::StatusOr<IntrinsicsReport> CalibrateIntrinsicsFromFiles(
    const std::vector<std::filesystem::path>& image_paths, const IntrinsicsOptions& options) {
  DON_RETURN_IF_ERROR(options.board.Validate());
  if (static_cast<int>(image_paths.size()) < options.min_views) {
    return absl::InvalidArgumentError(
        absl::StrFormat("%d chessboard images given; intrinsic calibration needs at least %d",
                        static_cast<int>(image_paths.size()), options.min_views));
  }
  std::vector<IntrinsicsView> views;
  std::vector<bool> found(image_paths.size(), false);
  std::vector<std::string> missing;
  cv::Size size;
  ChessboardDetectionOptions detection_options;
  detection_options.canonical_order = false;
  for (size_t p = 0; p < image_paths.size(); ++p) {
    const std::filesystem::path& path = image_paths[p];
    const cv::Mat image = cv::imread(path.string(), cv::IMREAD_GRAYSCALE);
    if (image.empty()) {
      return absl::NotFoundError(absl::StrCat("cannot read image '", path.string(), "'"));
    }
    if (size.area() == 0) {
      size = image.size();
    } else if (image.size() != size) {
      return absl::InvalidArgumentError(
          absl::StrFormat("image '%s' is %d x %d; the first image is %d x %d", path.string(),
                          image.cols, image.rows, size.width, size.height));
    }
    absl::StatusOr<ChessboardDetection> detection =
        DetectChessboard(image, options.board, detection_options);
    if (detection.ok()) {
      views.push_back({path.filename().string(), *std::move(detection)});
      found[p] = true;
    } else if (absl::IsNotFound(detection.status())) {
      missing.push_back(path.filename().string());
    } else {
      return detection.status();
    }
  }
  if (static_cast<int>(views.size()) < options.min_views) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "chessboard (%d x %d inner corners) found in %d of %d images, need %d; not found in: %s",
        options.board.inner_cols, options.board.inner_rows, static_cast<int>(views.size()),
        static_cast<int>(image_paths.size()), options.min_views, absl::StrJoin(missing, ", ")));
  }
  DON_ASSIGN_OR_RETURN(IntrinsicsReport report,
                       CalibrateIntrinsics(views, size.width, size.height, options));
  // Report the images without a board too, in input order.
  std::vector<IntrinsicsViewReport> all;
  size_t next = 0;
  for (size_t p = 0; p < image_paths.size(); ++p) {
    if (found[p]) {
      all.push_back(report.views[next++]);
    } else {
      IntrinsicsViewReport missing_view;
      missing_view.name = image_paths[p].filename().string();
      all.push_back(missing_view);
    }
  }
  report.views = std::move(all);
  return report;
}

}  // namespace don::calib
