#include "core/training/loss.h"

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

// Rows of a (D x H x W) descriptor image at flat pixel indices -> N x D.
torch::Tensor Gather(const torch::Tensor& descriptors, const torch::Tensor& flat) {
  const int64_t dim = descriptors.size(0);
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
  terms.matches = matches_a.size(0);
  if (terms.matches == 0) {
    terms.total = (da.sum() + db.sum()) * 0.0;
    return terms;
  }
  const int64_t dim = da.size(0), height = db.size(1), width = db.size(2);
  namespace F = torch::nn::functional;
  const torch::Tensor fa = F::normalize(da.reshape({dim, -1}), F::NormalizeFuncOptions().dim(0));
  const torch::Tensor fb = F::normalize(db.reshape({dim, -1}), F::NormalizeFuncOptions().dim(0));
  const torch::Tensor qa = fa.index_select(1, matches_a).t();  // N x D
  const torch::Tensor positive = (qa * fb.index_select(1, matches_b).t()).sum(1, true);  // N x 1
  const torch::Tensor b_u = matches_b.remainder(width), b_v = matches_b.div(width, "floor");
  std::vector<torch::Tensor> logits = {positive};
  std::vector<torch::Tensor> valid = {torch::ones_like(positive, torch::kBool)};
  // Local negatives: random pixels at 2..radius px from the true match.
  if (o.local_negatives > 0) {
    const int64_t n = matches_b.size(0), k = o.local_negatives;
    const torch::Tensor radius =
        torch::rand({n, k}).to(fb.device()) * (o.local_radius_px - 2.0) + 2.0;
    const torch::Tensor angle = torch::rand({n, k}).to(fb.device()) * (2.0 * M_PI);
    const torch::Tensor u = (b_u.unsqueeze(1).to(torch::kFloat) + radius * angle.cos())
                                .round().clamp(0, width - 1).to(torch::kInt64);
    const torch::Tensor v = (b_v.unsqueeze(1).to(torch::kFloat) + radius * angle.sin())
                                .round().clamp(0, height - 1).to(torch::kInt64);
    const torch::Tensor flat = (v * width + u).reshape({-1});
    const torch::Tensor local = fb.index_select(1, flat).t().reshape({n, k, dim});
    logits.push_back((local * qa.unsqueeze(1)).sum(2));  // N x K
    const torch::Tensor gap = ((u - b_u.unsqueeze(1)).pow(2) + (v - b_v.unsqueeze(1)).pow(2))
                                  .to(torch::kFloat);
    valid.push_back(gap > o.exclusion_radius_px * o.exclusion_radius_px);
  }
  // Pool negatives (masked and background pixels of B), by one matrix product.
  std::vector<torch::Tensor> pools;
  for (const torch::Tensor& p : {s.masked_pool_b, s.background_pool_b}) {
    if (p.defined() && p.numel() > 0) pools.push_back(p);
  }
  if (!pools.empty()) {
    const torch::Tensor pool = torch::cat(pools);
    logits.push_back(torch::mm(qa, fb.index_select(1, pool)));  // N x P
    const torch::Tensor pool_u = pool.remainder(width), pool_v = pool.div(width, "floor");
    const torch::Tensor gap = ((pool_u.unsqueeze(0) - b_u.unsqueeze(1)).pow(2) +
                               (pool_v.unsqueeze(0) - b_v.unsqueeze(1)).pow(2))
                                  .to(torch::kFloat);
    valid.push_back(gap > o.exclusion_radius_px * o.exclusion_radius_px);
  }
  const torch::Tensor all_valid = torch::cat(valid, 1);
  const torch::Tensor scores = torch::cat(logits, 1);
  const torch::Tensor masked =
      (scores / o.temperature).masked_fill(all_valid.logical_not(), -1e9);
  const torch::Tensor target = torch::zeros({terms.matches}, matches_a.options());
  terms.total = F::cross_entropy(masked, target);
  terms.match = terms.total.item<double>();
  // "Hard negatives" here: negatives scoring above the true match.
  const torch::Tensor negatives = scores.slice(1, 1);
  const torch::Tensor negatives_valid = all_valid.slice(1, 1);
  const int64_t count = negatives_valid.sum().item<int64_t>();
  terms.hard_negative_rate =
      count > 0 ? ((negatives > positive) & negatives_valid).sum().item<double>() / count : 0.0;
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
