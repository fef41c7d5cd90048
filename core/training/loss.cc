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
  const int64_t dim = da.size(0);
  const torch::Tensor fa = torch::nn::functional::normalize(
      da.reshape({dim, -1}), torch::nn::functional::NormalizeFuncOptions().dim(0));
  const torch::Tensor fb = torch::nn::functional::normalize(
      db.reshape({dim, -1}), torch::nn::functional::NormalizeFuncOptions().dim(0));
  const torch::Tensor qa = fa.index_select(1, matches_a).t();  // N x D
  const torch::Tensor qb = fb.index_select(1, matches_b).t();
  const torch::Tensor logits_ab = torch::mm(qa, fb) / o.temperature;  // N x HW
  const torch::Tensor logits_ba = torch::mm(qb, fa) / o.temperature;
  const torch::Tensor loss_ab = torch::nn::functional::cross_entropy(logits_ab, matches_b);
  const torch::Tensor loss_ba = torch::nn::functional::cross_entropy(logits_ba, matches_a);
  terms.total = 0.5 * (loss_ab + loss_ba);
  terms.match = terms.total.item<double>();
  // "Hard negatives" here: pixels scoring above the true match, as a fraction of all pixels.
  const torch::Tensor true_logit = logits_ab.gather(1, matches_b.unsqueeze(1));
  terms.hard_negative_rate = (logits_ab > true_logit).to(torch::kFloat).mean().item<double>();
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

}  // namespace don::training
