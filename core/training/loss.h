#pragma once
// Losses on dense descriptor images (paper §3.1 and the later "levers" in DESIGN.md).
//
// Descriptor images are D x H x W tensors; pixels are addressed by flat index v * W + u.
//
// 1. Pixelwise contrastive loss (paper eq. 1-3), with the non-match terms computed against a
//    shared pool of non-match pixels of image B by one matrix product instead of a gather per
//    (match, non-match) pair:
//      L_match = 1/N sum_i ||a_i - b_i||^2
//      L_masked = 1/N_hard sum_{i,j} max(0, M_m - ||a_i - p_j||)^2   over masked pool pixels j
//      L_background = same over background pool pixels with margin M_b
//    where N_hard counts the terms > 0 ("hard-negative scaling"; without it the sum is divided
//    by the number of terms). Pool pixels within `exclusion_radius_px` of match i's true pixel
//    b_i are not non-matches of i. With pools of 75 + 75 pixels this is the paper's 150
//    non-matches per match, shared between the matches of one pair.
//      ||a - p||^2 = ||a||^2 + ||p||^2 - 2 a.p   (N x P via one GEMM)
// 2. Pixelwise NT-Xent (InfoNCE) on unit-length descriptors: for each match i, a softmax with
//    logits a_i . b(u) / temperature over the true pixel b_i (the target) and negatives u of B:
//    the pool pixels (masked + background) and `local_negatives` pixels 2..`local_radius_px`
//    around b_i, which teach the peak to be sharp where the best-match search needs it. It
//    optimises the best-match search used at test time, with no margins. (A softmax over all
//    H x W pixels is the exact version; at 320x240 it costs ~6 s per step here, mostly fresh
//    memory for the N x H x W logits, so negatives are sampled.) The exclusion radius is applied
//    sparsely (the few pool pixels near each true match), and the N x P pool logits pass through
//    few elementwise kernels (loss.cc; bench/loss_bench measures it in the cpu-default preset).
//
// Descriptor images may be in either memory layout (contiguous D x H x W, or the network's
// channels-last output, a D x H x W view of H x W x D memory); rows are gathered without copies.

#include <torch/torch.h>

#include <string>

#include "absl/status/statusor.h"

namespace don::training {

enum class LossType { kPixelwiseContrastive, kPixelwiseNtXent };
std::string LossTypeName(LossType type);
absl::StatusOr<LossType> ParseLossType(const std::string& name);

struct LossOptions {
  LossType type = LossType::kPixelwiseContrastive;
  double masked_margin = 0.5;
  double background_margin = 0.5;
  bool hard_negative_scaling = true;
  bool use_background_nonmatches = true;  ///< false: the "no-masking" style ablation uses one pool
  double exclusion_radius_px = 2.0;
  double temperature = 0.1;        ///< NT-Xent
  int ntxent_max_matches = 1024;   ///< matches used per pair by NT-Xent
  int local_negatives = 8;         ///< NT-Xent: negatives per match near its true pixel
  double local_radius_px = 10.0;
};

/// The supervision of one image pair (flat pixel indices, int64 tensors on the descriptors'
/// device).
struct PairSupervision {
  torch::Tensor matches_a, matches_b;  ///< N each
  torch::Tensor masked_pool_b;         ///< P_m pixels of B on the object mask
  torch::Tensor background_pool_b;     ///< P_b pixels of B off the mask
};

struct LossTerms {
  torch::Tensor total;  ///< scalar, differentiable
  double match = 0, masked_nonmatch = 0, background_nonmatch = 0, cross_object = 0;
  /// Fraction of non-match terms that are > 0 (the hard negatives), over both pools.
  double hard_negative_rate = 0;
  int64_t matches = 0;
};

/// The loss of one pair. `descriptors_a` and `descriptors_b` are D x H x W.
LossTerms PairLoss(const torch::Tensor& descriptors_a, const torch::Tensor& descriptors_b,
                   const PairSupervision& supervision, const LossOptions& options);

/// Cross-object loss (paper §4.1.i): A and B show different objects, so every pixel of A's
/// object is a non-match of every pixel of B's object. For object pixels a_i of A (N) and b_j of
/// B (M), all N x M pairs, by one matrix product:
///   L_cross = 1/N_hard sum_{i,j} max(0, margin - ||a_i - b_j||)^2
/// with hard-negative scaling (N_hard = terms > 0) or, without it, divided by N x M. Reported as
/// `cross_object` and `hard_negative_rate`.
LossTerms CrossObjectLoss(const torch::Tensor& descriptors_a, const torch::Tensor& descriptors_b,
                          const torch::Tensor& object_pixels_a,
                          const torch::Tensor& object_pixels_b, double margin,
                          bool hard_negative_scaling);

}  // namespace don::training
