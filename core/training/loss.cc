#include "core/training/loss.h"

#include <cmath>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"

namespace don::training {

std::string LossTypeName(LossType type) {
  return type == LossType::kPixelwiseNtXent ? "ntxent" : "contrastive";
}

absl::StatusOr<LossType> ParseLossType(const std::string& name) {
  if (name == "contrastive") return LossType::kPixelwiseContrastive;
  if (name == "ntxent") return LossType::kPixelwiseNtXent;
  return absl::InvalidArgumentError(
      absl::StrCat("unknown loss '", name, "' (known: contrastive, ntxent)"));
}

namespace {

// Rows of a (D x H x W) descriptor image at flat pixel indices -> N x D. Reads the image in its
// own memory layout without a copy: pixel-major (channels-last network output, stride 1 along D)
// or channel-major (contiguous D x H x W).
torch::Tensor Gather(const torch::Tensor& descriptors, const torch::Tensor& flat) {
  const int64_t dim = descriptors.size(0);
  if (descriptors.stride(0) == 1 && dim > 1) {
    return descriptors.permute({1, 2, 0}).reshape({-1, dim}).index_select(0, flat);
  }
  return descriptors.reshape({dim, -1}).index_select(1, flat).t();
}

// Non-match hinge terms of matches (N x D, true pixels b_uv N x 2) against a pool of pixels.
struct HingeResult {
  torch::Tensor sum;  // scalar
  int64_t hard = 0, total = 0;
};

HingeResult PoolHinge(const torch::Tensor& a, const torch::Tensor& b_uv,
                      const torch::Tensor& descriptors_b, const torch::Tensor& pool, int64_t width,
                      double margin, double exclusion_radius_px) {
  HingeResult result;
  if (pool.numel() == 0 || a.size(0) == 0) {
    result.sum = torch::zeros({}, a.options());
    return result;
  }
  const torch::Tensor p = Gather(descriptors_b, pool);  // P x D
  const torch::Tensor squared = (a.pow(2).sum(1, true) + p.pow(2).sum(1).unsqueeze(0) -
                                 2.0 * torch::mm(a, p.t()))
                                    .clamp_min(0.0);
  const torch::Tensor distance = (squared + 1e-12).sqrt();  // N x P
  // Exclude pool pixels near each match's true pixel.
  const torch::Tensor pool_uv =
      torch::stack({pool.remainder(width), pool.div(width, "floor")}, 1).to(torch::kFloat);
  const torch::Tensor pixel_gap = torch::cdist(b_uv, pool_uv);  // N x P
  const torch::Tensor valid = pixel_gap > exclusion_radius_px;
  const torch::Tensor hinge = (margin - distance).clamp_min(0.0).pow(2) * valid;
  result.sum = hinge.sum();
  result.hard = (hinge > 0).sum().item<int64_t>();
  result.total = valid.sum().item<int64_t>();
  return result;
}

LossTerms ContrastiveLoss(const torch::Tensor& da, const torch::Tensor& db,
                          const PairSupervision& s, const LossOptions& o) {
  LossTerms terms;
  const int64_t width = db.size(2);
  const torch::Tensor a = Gather(da, s.matches_a);
  const torch::Tensor b = Gather(db, s.matches_b);
  terms.matches = a.size(0);
  const torch::Tensor match = a.size(0) > 0 ? (a - b).pow(2).sum(1).mean()
                                            : torch::zeros({}, da.options());
  const torch::Tensor b_uv =
      torch::stack({s.matches_b.remainder(width), s.matches_b.div(width, "floor")}, 1)
          .to(torch::kFloat);
  HingeResult masked = PoolHinge(a, b_uv, db, s.masked_pool_b, width, o.masked_margin,
                                 o.exclusion_radius_px);
  HingeResult background;
  if (o.use_background_nonmatches) {
    background = PoolHinge(a, b_uv, db, s.background_pool_b, width, o.background_margin,
                           o.exclusion_radius_px);
  } else {
    background.sum = torch::zeros({}, da.options());
  }
  auto scale = [&](const HingeResult& h) {
    const int64_t denominator = o.hard_negative_scaling ? h.hard : h.total;
    return h.sum / static_cast<double>(std::max<int64_t>(1, denominator));
  };
  const torch::Tensor masked_loss = scale(masked), background_loss = scale(background);
  terms.total = match + masked_loss + background_loss;
  terms.match = match.item<double>();
  terms.masked_nonmatch = masked_loss.item<double>();
  terms.background_nonmatch = background_loss.item<double>();
  const int64_t all = masked.total + background.total;
  terms.hard_negative_rate =
      all > 0 ? static_cast<double>(masked.hard + background.hard) / all : 0.0;
  return terms;
}

// Flat pixel indices (int64) -> pixel coordinates (u, v) as float vectors.
std::pair<torch::Tensor, torch::Tensor> PixelCoordinates(const torch::Tensor& flat, int64_t width) {
  const torch::Tensor as_float = flat.to(torch::kFloat);
  const torch::Tensor v = (as_float / static_cast<float>(width)).floor_();
  return {as_float - v * static_cast<float>(width), v};
}

// Row-wise unit length (N x D), as F::normalize(p=2, eps=1e-12).
torch::Tensor UnitRows(const torch::Tensor& x) {
  return x / x.norm(2, 1, true).clamp_min(1e-12);
}

// The (match, pool pixel) pairs closer than the exclusion radius: with a pool of P pixels
// spread over the image, each match has only a few pool pixels within a few pixels of its
// true match, so they are found by looking up each match's neighbourhood in a pixel -> pool
// entries map (O(N r^2 + P + H W)) instead of comparing all N x P pairs. Returns the flat
// indices i * P + j. Indices must be CPU int64 tensors.
std::vector<int64_t> ExcludedPairs(const torch::Tensor& matches_b, const torch::Tensor& pool,
                                   int64_t width, int64_t height, double radius_px) {
  std::vector<int64_t> excluded;
  if (radius_px < 0) return excluded;
  const int64_t pixels = width * height, p_count = pool.size(0), n = matches_b.size(0);
  const int64_t* pool_data = pool.data_ptr<int64_t>();
  const int64_t* match_data = matches_b.data_ptr<int64_t>();
  std::vector<int32_t> head(static_cast<size_t>(pixels), -1), next(static_cast<size_t>(p_count));
  for (int64_t j = 0; j < p_count; ++j) {  // pool entries of each pixel (the pool may repeat)
    next[j] = head[pool_data[j]];
    head[pool_data[j]] = static_cast<int32_t>(j);
  }
  const int64_t reach = static_cast<int64_t>(std::floor(radius_px));
  const double radius_squared = radius_px * radius_px;
  for (int64_t i = 0; i < n; ++i) {
    const int64_t u = match_data[i] % width, v = match_data[i] / width;
    for (int64_t dv = -reach; dv <= reach; ++dv) {
      if (v + dv < 0 || v + dv >= height) continue;
      for (int64_t du = -reach; du <= reach; ++du) {
        if (u + du < 0 || u + du >= width) continue;
        if (static_cast<double>(du * du + dv * dv) > radius_squared) continue;
        for (int32_t j = head[(v + dv) * width + u + du]; j >= 0; j = next[j]) {
          excluded.push_back(i * p_count + j);
        }
      }
    }
  }
  return excluded;
}

// Pixelwise NT-Xent: loss_i = -s_i0 + log(exp(s_i0) + sum_j exp(s_ij)) over the valid
// negatives j, s = a.b / T (= cross entropy with the true match as the target class).
// Cost notes (the cpu-default preset's loss was 23-30% of a training step, issue 28): the N x P
// pool logits are the only large tensor, and they are touched by few passes: 1/T is folded
// into the N x D queries, excluded (match, pool pixel) pairs are found sparsely and set to
// -1e9 in place, the true match joins through logaddexp (no N x (1 + P) concatenation), and
// the logged statistics are computed without autograd and read back in one copy. Only the
// gathered rows are normalised, not whole images (for unit descriptors a no-op up to
// rounding; it keeps the loss correct for networks without unit scaling).
LossTerms NtXentLoss(const torch::Tensor& da, const torch::Tensor& db, const PairSupervision& s,
                     const LossOptions& o) {
  LossTerms terms;
  torch::Tensor matches_a = s.matches_a, matches_b = s.matches_b;
  if (matches_a.size(0) > o.ntxent_max_matches) {
    const torch::Tensor keep = torch::randperm(matches_a.size(0), matches_a.options())
                                   .slice(0, 0, o.ntxent_max_matches);
    matches_a = matches_a.index_select(0, keep);
    matches_b = matches_b.index_select(0, keep);
  }
  const int64_t n = matches_a.size(0);
  terms.matches = n;
  if (n == 0) {
    terms.total = (da.sum() + db.sum()) * 0.0;
    return terms;
  }
  const int64_t dim = da.size(0), height = db.size(1), width = db.size(2);
  const float exclusion_squared =
      static_cast<float>(o.exclusion_radius_px * o.exclusion_radius_px);

  // Everything gathered from B in one index_select: true matches, local negatives, the pool.
  std::vector<torch::Tensor> b_indices = {matches_b};
  torch::Tensor local_valid;
  const int64_t k = o.local_negatives;
  if (k > 0) {
    // Local negatives: random pixels at 2..radius px from the true match.
    const auto [b_u, b_v] = PixelCoordinates(matches_b, width);
    const torch::Tensor radius =
        torch::rand({n, k}, b_u.options()) * (o.local_radius_px - 2.0) + 2.0;
    const torch::Tensor angle = torch::rand({n, k}, b_u.options()) * (2.0 * M_PI);
    const torch::Tensor u = (b_u.unsqueeze(1) + radius * angle.cos()).round().clamp(0, width - 1);
    const torch::Tensor v = (b_v.unsqueeze(1) + radius * angle.sin()).round().clamp(0, height - 1);
    b_indices.push_back((v * width + u).to(torch::kInt64).reshape({-1}));
    local_valid =
        ((u - b_u.unsqueeze(1)).square() + (v - b_v.unsqueeze(1)).square()).gt(exclusion_squared);
  }
  std::vector<torch::Tensor> pools;
  for (const torch::Tensor& p : {s.masked_pool_b, s.background_pool_b}) {
    if (p.defined() && p.numel() > 0) pools.push_back(p);
  }
  const torch::Tensor pool = pools.empty() ? torch::Tensor() : torch::cat(pools);
  if (pool.defined()) b_indices.push_back(pool);

  // Queries scaled by 1/T, so that every logit below is already divided by the temperature.
  const torch::Tensor qa = UnitRows(Gather(da, matches_a)) * (1.0 / o.temperature);  // N x D
  const torch::Tensor gathered_b = UnitRows(Gather(db, torch::cat(b_indices)));  // (N+NK+P) x D
  const torch::Tensor positive = (qa * gathered_b.slice(0, 0, n)).sum(1);         // N
  std::vector<torch::Tensor> negatives;
  int64_t valid_count = 0;
  if (k > 0) {
    const torch::Tensor local = gathered_b.slice(0, n, n + n * k).reshape({n, k, dim});
    negatives.push_back((local * qa.unsqueeze(1)).sum(2).masked_fill(local_valid.logical_not(),
                                                                      -1e9));  // N x K
    valid_count += local_valid.sum().item<int64_t>();
  }
  if (pool.defined()) {
    torch::Tensor pool_logits = torch::mm(qa, gathered_b.slice(0, n + n * k).t());  // N x P
    const std::vector<int64_t> excluded =
        ExcludedPairs(matches_b.to(torch::kCPU), pool.to(torch::kCPU), width, height,
                      o.exclusion_radius_px);
    if (!excluded.empty()) {
      const torch::Tensor flat =
          torch::from_blob(const_cast<int64_t*>(excluded.data()),
                           {static_cast<int64_t>(excluded.size())}, torch::kInt64)
              .to(pool_logits.device(), /*non_blocking=*/false, /*copy=*/true);  // owned: the
                                                 // backward of index_fill_ keeps the indices
      // In place on the product's output (its backward needs only its inputs); the gradient
      // of the overwritten entries is zero.
      pool_logits.view({-1}).index_fill_(0, flat, -1e9);
    }
    valid_count += n * pool.size(0) - static_cast<int64_t>(excluded.size());
    negatives.push_back(pool_logits);
  }
  if (negatives.empty()) {
    terms.total = positive.sum() * 0.0;
    return terms;
  }
  const torch::Tensor all_negatives =
      negatives.size() == 1 ? negatives[0] : torch::cat(negatives, 1);  // N x (K + P)
  terms.total =
      (torch::logaddexp(positive, torch::logsumexp(all_negatives, 1)) - positive).mean();
  // Logged statistics, without autograd, read back in one copy: the loss and the fraction of
  // valid negatives that score above the true match ("hard negatives" here; excluded ones are
  // at -1e9 and never count).
  torch::NoGradGuard no_grad;
  const torch::Tensor hard =
      all_negatives.detach().gt(positive.detach().unsqueeze(1)).sum().to(torch::kFloat);
  const torch::Tensor stats =
      torch::stack({terms.total.detach().to(torch::kFloat), hard}).to(torch::kCPU);
  const float* values = stats.data_ptr<float>();
  terms.match = values[0];
  terms.hard_negative_rate = valid_count > 0 ? values[1] / valid_count : 0.0;
  return terms;
}

}  // namespace

LossTerms PairLoss(const torch::Tensor& descriptors_a, const torch::Tensor& descriptors_b,
                   const PairSupervision& supervision, const LossOptions& options) {
  TORCH_CHECK(descriptors_a.dim() == 3 && descriptors_b.dim() == 3,
              "descriptor images must be D x H x W");
  if (options.type == LossType::kPixelwiseNtXent) {
    return NtXentLoss(descriptors_a, descriptors_b, supervision, options);
  }
  return ContrastiveLoss(descriptors_a, descriptors_b, supervision, options);
}

LossTerms CrossObjectLoss(const torch::Tensor& descriptors_a, const torch::Tensor& descriptors_b,
                          const torch::Tensor& object_pixels_a,
                          const torch::Tensor& object_pixels_b, double margin,
                          bool hard_negative_scaling) {
  TORCH_CHECK(descriptors_a.dim() == 3 && descriptors_b.dim() == 3,
              "descriptor images must be D x H x W");
  LossTerms terms;
  if (object_pixels_a.numel() == 0 || object_pixels_b.numel() == 0) {
    terms.total = (descriptors_a.sum() + descriptors_b.sum()) * 0.0;
    return terms;
  }
  const torch::Tensor a = Gather(descriptors_a, object_pixels_a);  // N x D
  const torch::Tensor b_uv = torch::zeros({a.size(0), 2}, a.options().dtype(torch::kFloat));
  // Exclusion radius -1: no pixel of B is near a "true match" (there is none).
  const HingeResult hinge = PoolHinge(a, b_uv, descriptors_b, object_pixels_b,
                                      descriptors_b.size(2), margin, -1.0);
  const int64_t denominator = hard_negative_scaling ? hinge.hard : hinge.total;
  terms.total = hinge.sum / static_cast<double>(std::max<int64_t>(1, denominator));
  terms.cross_object = terms.total.item<double>();
  terms.hard_negative_rate =
      hinge.total > 0 ? static_cast<double>(hinge.hard) / hinge.total : 0.0;
  return terms;
}

}  // namespace don::training
