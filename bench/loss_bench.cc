// Supervision and loss cost of the cpu-default preset against the network step it supervises
// (issue 28, "Done when" 5: everything but the network <= 10% of a step; issue 4 measured the
// paper's configuration).
//
// The configuration is the preset's own (core/training/presets.cc, "cpu-default", read through
// ApplyTrainingPreset, so it follows the preset): ResNet-18 + FPN, 160x120, D=16 unit
// descriptors, 2 pairs per step, pixelwise NT-Xent over up to 1,024 matches per pair against the
// masked + background pools (1,024 + 512 pixels), temperature 0.07, exclusion radius 3 px.
// In one run, alternating, it times:
//   supervision: per pair, FindCorrespondences (the preset's matches_per_pair sampled on A's
//     mask of a synthetic frame pair at the preset's resolution) and the pools;
//   loss: PairLoss forward + backward for the step's pairs on a 2P x D x H x W descriptor batch
//     (unit length, channels-last like the network's output), and the same for the previous
//     NT-Xent implementation (normalising whole images, int64 masks, several reads; kept here
//     as the baseline, "loss_before");
//   network: one training step of the preset's network (forward of the 2P images, a trivial
//     loss, backward, Adam) in --precision (default bf16).
//
//   build/loss_bench [--rounds=5] [--threads=2] [--precision=bf16|fp32]
// Ends with: RESULT supervision_ms=... loss_ms=... loss_before_ms=... network_step_ms=...
//   overhead_ratio=(supervision+loss)/network loss_speedup=before/after

#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <random>
#include <string>
#include <vector>

#include "core/common/allocator_policy.h"
#include "core/model/descriptor_net.h"
#include "core/training/correspondence_finder.h"
#include "core/training/loss.h"
#include "core/training/presets.h"
#include "core/training/trainer.h"

namespace {

using Clock = std::chrono::steady_clock;
using don::training::FrameGeometry;

double Ms(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double, std::milli>(b - a).count();
}

// A table plane 0.6 m below a camera looking down, with a raised 12 cm box as the "object".
FrameGeometry SyntheticFrame(double x_offset_m, int width) {
  FrameGeometry f;
  f.camera = don::geometry::PinholeCamera::Carmine().Scaled(width / 640.0);
  f.X_WC = Eigen::Isometry3d::Identity();
  f.X_WC.translation() = Eigen::Vector3d(x_offset_m, 0, 0);
  const int w = f.camera.width(), h = f.camera.height();
  f.depth_mm = cv::Mat(h, w, CV_16UC1);
  f.mask = cv::Mat::zeros(h, w, CV_8UC1);
  for (int v = 0; v < h; ++v) {
    for (int u = 0; u < w; ++u) {
      const double x = (u - f.camera.cx()) / f.camera.fx() * 0.6 + x_offset_m;
      const double y = (v - f.camera.cy()) / f.camera.fy() * 0.6;
      const bool object = std::abs(x) < 0.12 && std::abs(y) < 0.09;
      f.depth_mm.at<uint16_t>(v, u) = object ? 500 : 600;
      f.mask.at<uint8_t>(v, u) = object;
    }
  }
  return f;
}

torch::Tensor Pool(const cv::Mat& mask, bool on, int count, std::mt19937* rng) {
  std::vector<int64_t> pixels;
  for (int i = 0; i < static_cast<int>(mask.total()); ++i)
    if ((mask.data[i] != 0) == on) pixels.push_back(i);
  std::uniform_int_distribution<size_t> pick(0, pixels.size() - 1);
  std::vector<int64_t> out(count);
  for (auto& p : out) p = pixels[pick(*rng)];
  return torch::tensor(out, torch::kInt64);
}


// The NT-Xent of core/training/loss.cc before issue 28, op for op (the baseline).
double NtXentBefore(const torch::Tensor& da, const torch::Tensor& db,
                    const don::training::PairSupervision& s,
                    const don::training::LossOptions& o, torch::Tensor* total) {
  namespace F = torch::nn::functional;
  torch::Tensor matches_a = s.matches_a, matches_b = s.matches_b;
  if (matches_a.size(0) > o.ntxent_max_matches) {
    const torch::Tensor keep = torch::randperm(matches_a.size(0), matches_a.options())
                                   .slice(0, 0, o.ntxent_max_matches);
    matches_a = matches_a.index_select(0, keep);
    matches_b = matches_b.index_select(0, keep);
  }
  const int64_t dim = da.size(0), width = db.size(2);
  const torch::Tensor fa = F::normalize(da.reshape({dim, -1}), F::NormalizeFuncOptions().dim(0));
  const torch::Tensor fb = F::normalize(db.reshape({dim, -1}), F::NormalizeFuncOptions().dim(0));
  const torch::Tensor qa = fa.index_select(1, matches_a).t();
  const torch::Tensor positive = (qa * fb.index_select(1, matches_b).t()).sum(1, true);
  const torch::Tensor b_u = matches_b.remainder(width), b_v = matches_b.div(width, "floor");
  std::vector<torch::Tensor> logits = {positive};
  std::vector<torch::Tensor> valid = {torch::ones_like(positive, torch::kBool)};
  const torch::Tensor pool = torch::cat({s.masked_pool_b, s.background_pool_b});
  logits.push_back(torch::mm(qa, fb.index_select(1, pool)));
  const torch::Tensor pool_u = pool.remainder(width), pool_v = pool.div(width, "floor");
  const torch::Tensor gap = ((pool_u.unsqueeze(0) - b_u.unsqueeze(1)).pow(2) +
                             (pool_v.unsqueeze(0) - b_v.unsqueeze(1)).pow(2))
                                .to(torch::kFloat);
  valid.push_back(gap > o.exclusion_radius_px * o.exclusion_radius_px);
  const torch::Tensor all_valid = torch::cat(valid, 1);
  const torch::Tensor scores = torch::cat(logits, 1);
  const torch::Tensor masked = (scores / o.temperature).masked_fill(all_valid.logical_not(), -1e9);
  *total = F::cross_entropy(masked, torch::zeros({matches_a.size(0)}, matches_a.options()));
  double value = total->item<double>();
  const torch::Tensor negatives = scores.slice(1, 1);
  const torch::Tensor negatives_valid = all_valid.slice(1, 1);
  const int64_t count = negatives_valid.sum().item<int64_t>();
  value += count > 0 ? ((negatives > positive) & negatives_valid).sum().item<double>() / count : 0;
  return value;
}

}  // namespace

int main(int argc, char** argv) {
  int rounds = 5, threads = 2;
  std::string precision_name = "bf16";
  for (int i = 1; i < argc; ++i) {
    char value[32];
    if (std::sscanf(argv[i], "--rounds=%d", &rounds) == 1) continue;
    if (std::sscanf(argv[i], "--threads=%d", &threads) == 1) continue;
    if (std::sscanf(argv[i], "--precision=%31s", value) == 1) {
      precision_name = value;
      continue;
    }
    std::fprintf(stderr, "usage: %s [--rounds=N] [--threads=N] [--precision=bf16|fp32]\n", argv[0]);
    return 2;
  }
  const auto precision = don::model::ParsePrecision(precision_name);
  if (!precision.ok()) {
    std::fprintf(stderr, "%s\n", precision.status().ToString().c_str());
    return 2;
  }
  don::common::UseCachingMallocPolicy();
  torch::set_num_threads(threads);
  torch::manual_seed(1);
  std::mt19937 rng(1);

  don::training::TrainerOptions preset;
  if (auto status = don::training::ApplyTrainingPreset("cpu-default", &preset); !status.ok()) {
    std::fprintf(stderr, "%s\n", status.ToString().c_str());
    return 1;
  }
  const int width = preset.dataset.image_width;
  const FrameGeometry a = SyntheticFrame(0.0, width), b = SyntheticFrame(0.08, width);
  const int height = a.camera.height();
  const int pairs = preset.pairs_per_step, dim = preset.model.descriptor_dim;

  don::model::ModelConfig config = preset.model;
  config.precision = *precision;
  don::model::DescriptorNet net(config);
  net->train();
  torch::optim::Adam adam(net->parameters(), torch::optim::AdamOptions(1e-4).weight_decay(1e-4));
  const torch::Tensor images = torch::randint(0, 255, {2 * pairs, height, width, 3}, torch::kUInt8);

  // Unit descriptors in the network's output layout (channels-last memory).
  const torch::Tensor raw = torch::randn({2 * pairs, dim, height, width});
  torch::Tensor descriptors =
      torch::nn::functional::normalize(raw, torch::nn::functional::NormalizeFuncOptions().dim(1))
          .contiguous(at::MemoryFormat::ChannelsLast)
          .requires_grad_(true);
  don::training::LossOptions loss;
  loss.type = don::training::LossType::kPixelwiseNtXent;
  loss.temperature = preset.loss.temperature;
  loss.ntxent_max_matches = preset.loss.ntxent_max_matches;
  loss.local_negatives = preset.loss.local_negatives;
  loss.local_radius_px = preset.loss.local_radius_px;
  loss.exclusion_radius_px = preset.loss.exclusion_radius_px;
  don::training::CorrespondenceOptions correspondence;
  correspondence.max_samples = preset.matches_per_pair;

  double best_supervision = 1e18, best_loss = 1e18, best_before = 1e18, best_step = 1e18;
  int64_t matches = 0;
  for (int round = 0; round < rounds + 1; ++round) {  // round 0 warms up
    auto t0 = Clock::now();
    std::vector<don::training::PairSupervision> supervision(pairs);
    for (int p = 0; p < pairs; ++p) {
      auto found = don::training::FindCorrespondences(a, b, correspondence, &rng);
      if (!found.ok()) {
        std::fprintf(stderr, "correspondences: %s\n", found.status().ToString().c_str());
        return 1;
      }
      std::vector<int64_t> fa(found->flat_a.begin(), found->flat_a.end()),
          fb(found->flat_b.begin(), found->flat_b.end());
      supervision[p].matches_a = torch::tensor(fa, torch::kInt64);
      supervision[p].matches_b = torch::tensor(fb, torch::kInt64);
      supervision[p].masked_pool_b = Pool(b.mask, true, preset.masked_nonmatches, &rng);
      supervision[p].background_pool_b = Pool(b.mask, false, preset.background_nonmatches, &rng);
    }
    auto t1 = Clock::now();
    {
      torch::Tensor total = torch::zeros({});
      double logged = 0;
      for (int p = 0; p < pairs; ++p) {
        auto terms = don::training::PairLoss(descriptors[2 * p], descriptors[2 * p + 1],
                                             supervision[p], loss);
        total = total + terms.total;
        logged += terms.match + terms.hard_negative_rate;
      }
      (total / pairs).backward();
      descriptors.mutable_grad().reset();
      if (!std::isfinite(logged)) return 1;
    }
    auto t2 = Clock::now();
    {
      torch::Tensor total = torch::zeros({});
      double logged = 0;
      for (int p = 0; p < pairs; ++p) {
        torch::Tensor term;
        logged += NtXentBefore(descriptors[2 * p], descriptors[2 * p + 1], supervision[p], loss,
                               &term);
        total = total + term;
      }
      (total / pairs).backward();
      descriptors.mutable_grad().reset();
      if (!std::isfinite(logged)) return 1;
    }
    auto t3 = Clock::now();
    matches = supervision[0].matches_a.size(0);

    auto t4 = Clock::now();
    const torch::Tensor out = net->forward(net->NormalizeImages(images));
    const torch::Tensor step_loss = out.pow(2).mean();
    adam.zero_grad();
    step_loss.backward();
    adam.step();
    auto t5 = Clock::now();
    if (round == 0) continue;
    best_supervision = std::min(best_supervision, Ms(t0, t1));
    best_loss = std::min(best_loss, Ms(t1, t2));
    best_before = std::min(best_before, Ms(t2, t3));
    best_step = std::min(best_step, Ms(t4, t5));
    std::printf("round %d: supervision %.1f ms, loss %.1f ms (before: %.1f ms), network step "
                "%.1f ms (%s)\n",
                round, Ms(t0, t1), Ms(t1, t2), Ms(t2, t3), Ms(t4, t5),
                don::model::PrecisionName(net->config().precision).c_str());
  }
  std::printf("RESULT config=cpu-default pairs=%d matches_found=%lld ntxent_matches=%d pool=%d "
              "dim=%d threads=%d precision=%s supervision_ms=%.1f loss_ms=%.1f "
              "loss_before_ms=%.1f network_step_ms=%.1f overhead_ratio=%.4f loss_speedup=%.2f\n",
              pairs, static_cast<long long>(matches), loss.ntxent_max_matches,
              preset.masked_nonmatches + preset.background_nonmatches, dim, threads,
              don::model::PrecisionName(net->config().precision).c_str(), best_supervision,
              best_loss, best_before, best_step, (best_supervision + best_loss) / best_step,
              best_before / best_loss);
  return 0;
}
