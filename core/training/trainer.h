#pragma once
// Self-supervised training of a descriptor network on processed scenes (paper §3, appendix).
//
// Each step: sample `pairs_per_step` frame pairs (two frames of one scene >= 0.2 m apart),
// find correspondences by reprojection through the rendered depth, draw non-match pools on
// B's mask and background, augment (180-degree rotation, background randomisation, colour
// jitter — the correspondences follow the rotation), run all 2 x pairs images through the
// network as one batch, and take an Adam step on the mean pair loss.
//
// Checkpoints (model, optimizer state, step, log) are written to `output_dir/checkpoint/`
// every `checkpoint_every` steps, atomically; Run() resumes from an existing checkpoint, so a
// killed job continues where it stopped. Randomness is seeded per step (seed + step), so a
// resumed run samples the same pairs as an uninterrupted one would: pair k of a step is drawn
// from a generator seeded by (seed, step, k).
//
// Data-parallel (TrainerOptions::distributed, see distributed.h): world_size processes each
// train on pairs_per_step pairs of their own (pairs rank * pairs_per_step ... of the step's
// world_size * pairs_per_step) and average their gradients every step; rank 0 starts the others
// from its network and optimizer state (its checkpoint when it resumes) and alone writes the
// checkpoints and outputs.
//
// Reads only what a robot gives and the pipeline derives (RGB, rendered depth, masks, poses);
// never the simulator's ground_truth/.

#include <atomic>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "core/model/model_config.h"
#include "core/training/dataset.h"
#include "core/training/distributed.h"

namespace don::training {

/// Loss settings without Torch types (the Torch-facing LossOptions live in loss.h).
struct LossSettings {
  std::string type = "contrastive";  ///< "contrastive" (paper) or "ntxent"
  double masked_margin = 0.5, background_margin = 0.5;
  bool hard_negative_scaling = true;
  bool use_background_nonmatches = true;
  double temperature = 0.1;
  int ntxent_max_matches = 1024;
  int local_negatives = 8;          ///< NT-Xent: negatives per match near its true pixel
  double local_radius_px = 10.0;    ///< ... drawn at 2..radius px
  double exclusion_radius_px = 2.0; ///< negatives this close to the true match are ignored
};

struct TrainerOptions {
  std::vector<std::filesystem::path> scenes;
  std::filesystem::path output_dir;
  DatasetOptions dataset;
  model::ModelConfig model;
  LossSettings loss;
  int steps = 3500;
  int pairs_per_step = 1;
  double learning_rate = 1e-4;
  double weight_decay = 1e-4;
  int lr_decay_every = 250;
  double lr_decay = 0.9;
  int matches_per_pair = 10000;     ///< pixels sampled on A's mask
  int masked_nonmatches = 75;       ///< pool size on B's mask (paper: 150 per match, half each)
  int background_nonmatches = 75;   ///< pool size on B's background
  bool sample_matches_on_mask = true;  ///< false: the "no-masking" ablation
  double rotation_probability = 0.5;
  double background_randomization_probability = 0.5;
  /// Train on crop_width x crop_height windows of the images at the training resolution (0 x 0:
  /// the whole image). Each window holds as much of its image's object mask as fits, placed at
  /// random among such positions, and the supervision is kept inside both windows. The network
  /// is fully convolutional and describes whole images at the training resolution afterwards:
  /// cropping buys a finer descriptor resolution for the cost per step of the smaller image.
  int crop_width = 0, crop_height = 0;
  double colour_jitter = 0.0;       ///< 0 = off; else max relative brightness/contrast change
                                    ///< (also per-channel gain, gamma and a shading gradient)
  /// Probability that a pair is synthesised from one frame: B is A warped by a random similarity
  /// transform plus a smooth random displacement field (a stand-in for deformation), with its
  /// own photometric jitter; the matches are exact by construction.
  double synthetic_pair_probability = 0.0;
  double synthetic_max_rotation_deg = 30.0;
  double synthetic_max_scale = 1.3;      ///< scale drawn log-uniformly in [1/s, s]
  double synthetic_elastic_px = 0.03;    ///< displacement amplitude, as a fraction of the width
  /// Multi-object training (paper §4.1 and appendix). Each pair of a step is, with these
  /// probabilities, a cross-object pair (frames of two scenes whose labelled objects differ:
  /// every object pixel of one is a non-match of every object pixel of the other, see
  /// CrossObjectLoss) or a synthetic multi-object pair (a within-scene pair with another
  /// object's masked pixels pasted into both images: matches the paste occludes are dropped,
  /// and the pasted pixels join B's mask, so its non-match pool covers them); otherwise a
  /// single-object within-scene pair. Both need scene labels (DatasetOptions::scene_labels or
  /// each scene's scene_info.yaml) naming at least two different objects.
  double cross_object_probability = 0.0;
  double synthetic_multi_object_probability = 0.0;
  /// Probability that a pair is a cross-instance pair: frames of two scenes whose labelled
  /// objects differ, matched through each scene's canonical object frame (normalised box
  /// coordinates from the reconstruction; see canonical_frame.h), for class-consistent
  /// descriptors. Needs labels like the cross-object pairs; the three probabilities sum to <= 1.
  double cross_instance_probability = 0.0;
  double cross_instance_max_distance = 0.05;  ///< in normalised box coordinates
  int cross_object_pixels = 1024;    ///< object pixels sampled in each image (all N x N pairs)
  double cross_object_margin = 0.5;  ///< hinge margin of the cross-object non-matches
  int checkpoint_every = 100;
  int num_threads = 2;
  /// Fewer threads (down to 1) while other processes keep cores busy, back to num_threads when
  /// they are free again (thread_governor.h). Off: always num_threads. The server's training
  /// jobs turn it on.
  bool adaptive_threads = false;
  uint64_t seed = 1;
  /// Where training starts from: a model file (e.g. imported ImageNet weights), or empty.
  std::string initial_weights;
  /// Data-parallel training over several processes (world_size 1: this process alone).
  /// pairs_per_step is per rank; output_dir is needed on rank 0 only.
  DistributedOptions distributed;
};

struct TrainingProgress {
  int step = 0, total_steps = 0;
  double loss = 0, match_loss = 0, masked_nonmatch_loss = 0, background_nonmatch_loss = 0;
  double cross_object_loss = 0;  ///< mean over the step's pairs (0 for other pair types)
  int cross_object_pairs = 0, synthetic_multi_object_pairs = 0;  ///< of this step's pairs
  int cross_instance_pairs = 0;
  double hard_negative_rate = 0;
  double matches_per_pair = 0;
  double steps_per_second = 0, eta_seconds = 0;
  double learning_rate = 0;
  int threads = 0;  ///< threads the step ran on (TrainerOptions::adaptive_threads)
};

struct TrainingResult {
  std::filesystem::path model_path;  ///< output_dir/model.pt
  int steps = 0;
  int resumed_from_step = 0;  ///< 0 when it started fresh
  double seconds = 0;
  double final_loss = 0;
  /// Where the steps' wall-clock time went (this run's steps, checkpoints excluded): preparing
  /// pairs (sampling, correspondences, augmentation, batching), the network (forward, backward
  /// through it, optimizer step) and the loss (forward; its backward is inside the network's).
  double data_seconds = 0, network_seconds = 0, loss_seconds = 0;
  /// Data-parallel runs: the steps' time in the gradient all-reduce (waiting for the slowest
  /// rank included; not in network_seconds) and the bytes one all-reduce carries.
  double allreduce_seconds = 0;
  int64_t allreduce_bytes = 0;
  /// Sum of all parameters at the end (float64): equal on every rank of a data-parallel run.
  double parameter_sum = 0;
};

/// Called every step; return false to cancel (the run checkpoints and returns CANCELLED).
using ProgressCallback = std::function<bool(const TrainingProgress&)>;

absl::Status ValidateTrainerOptions(const TrainerOptions& options);

/// Sets the training resolution to width x width * 3 / 4 and scales the crop with it, so that a
/// crop covers the same share of the image (160x120 of 320x240 becomes 32x24 of 64x48); a crop
/// that would come out under 16 pixels becomes no crop (whole images). `don train --width` and
/// the server's image_width override both go through here.
void SetTrainingWidth(int width, TrainerOptions* options);

/// Trains (or resumes) and writes output_dir/model.pt, config.yaml, training_log.csv and
/// descriptor_stats.yaml (data-parallel: rank 0 writes them; the others write nothing and
/// return an empty model_path).
absl::StatusOr<TrainingResult> Train(const TrainerOptions& options,
                                     const ProgressCallback& progress = nullptr);

}  // namespace don::training
