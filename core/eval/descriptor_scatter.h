#pragma once
// Where objects sit in descriptor space (paper Fig. 5a/b): descriptors of pixels sampled on each
// object of several single-object scenes, drawn as a 2-D scatter, and a number for how well the
// objects are separated.
//
// Pixels are sampled inside each frame's object mask from `don process` (the self-supervised
// masks, no simulator ground truth), and grouped by the scene's object label
// (`scene_info.yaml`), so scenes of one object pool their samples. Optionally background pixels
// (outside the mask) form one more group.
//
// Separation: the fraction of object samples whose nearest object sample from ANOTHER frame in
// descriptor space (Euclidean, background excluded) carries the same label. Leaving the sample's
// own frame out matters: neighbouring pixels of one image have nearly equal descriptors, so
// within a frame the nearest neighbour is almost always on the same object whatever the model.
// Chance level is the sum over objects of (share of samples)^2; 1.0 means that no sample's
// nearest neighbour in the other frames lies on another object.

#include <filesystem>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "core/model/descriptor_model.h"
#include "opencv2/core.hpp"

namespace don::eval {

struct ScatterOptions {
  int frames_per_scene = 4;      ///< evenly spaced over the scene's kept frames
  int pixels_per_object = 2000;  ///< per label, spread over its scenes and frames
  int background_pixels = 0;     ///< 0: no background group
  int image_width = 160;         ///< the model's resolution (height keeps the aspect ratio)
  uint64_t seed = 1;
};

struct ScatterGroup {
  std::string label;
  cv::Mat descriptors;  ///< N x D, CV_32F, one row per sampled pixel
  /// The frame each row was sampled from (ids unique across scenes); empty: every row is its
  /// own frame (only the row itself is left out).
  std::vector<int> frame_ids;
  bool background = false;
};

struct DescriptorScatter {
  int dim = 0;
  std::vector<ScatterGroup> groups;
  double nn_same_object = 0;  ///< see the header comment
  double chance = 0;          ///< the same fraction for randomly labelled samples
  /// For D > 2, the 2-D projection used for drawing: the first two principal components of all
  /// samples (mean 1 x D, basis 2 x D); empty for D <= 2.
  cv::Mat projection_mean, projection_basis;
};

/// Samples descriptors of `model` (run at options.image_width) on the object of every scene.
/// INVALID_ARGUMENT when a scene has no object label, holds several objects, has no masks, or
/// when fewer than two labels are given; the message names the scene.
absl::StatusOr<DescriptorScatter> SampleDescriptorScatter(
    const model::DescriptorModel& model, const std::vector<std::filesystem::path>& scenes,
    const ScatterOptions& options);

/// The leave-one-frame-out nearest-neighbour agreement over `groups`' non-background rows, and
/// its chance level. Returns {agreement, chance}; {NaN, NaN} with fewer than two samples.
std::pair<double, double> NearestNeighbourAgreement(const std::vector<ScatterGroup>& groups);

/// The scatter (BGR, ready for cv::imwrite): D=1 against zero, D=2 as is, D>2 on the first two
/// principal components (the axes say which). One colour per group, with a legend.
cv::Mat DrawDescriptorScatter(const DescriptorScatter& scatter, const std::string& title);

}  // namespace don::eval
