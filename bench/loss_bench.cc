// Supervision cost against the network step it supervises (issue 4, "Done when": match finding +
// non-match sampling + loss forward and backward for 10,000 candidate matches x 150 non-matches
// at D=16 must take <= 10% of a 320x240 ResNet-34 step).
//
// In one run, alternating, it times:
//   supervision: FindCorrespondences (10,000 pixels sampled on A's mask, reprojected into B with
//     the field-of-view and occlusion checks) on a synthetic 320x240 frame pair, the masked and
//     background pools (75 + 75 = 150 non-matches per match, shared by all matches: one GEMM),
//     and the pixelwise contrastive loss with hard-negative scaling, forward and backward, on a
//     16 x 240 x 320 descriptor image pair;
//   network: one training step of ResNet-34 (dilated, stride 8, D=16) at 320x240 on an image
//     pair: forward, backward, Adam.
//
//   build/loss_bench [--rounds=3] [--threads=2]
// Ends with: RESULT supervision_ms=... r34_320_step_ms=... ratio=...   (target ratio <= 0.10)

#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <random>
#include <string>

#include "core/model/descriptor_net.h"
#include "core/training/correspondence_finder.h"
#include "core/training/loss.h"

namespace {

using Clock = std::chrono::steady_clock;
using don::training::FrameGeometry;

double Ms(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double, std::milli>(b - a).count();
}

// A table plane 0.6 m below a camera looking down, with a raised 12 cm box as the "object".
FrameGeometry SyntheticFrame(double x_offset_m) {
  FrameGeometry f;
  f.camera = don::geometry::PinholeCamera::Carmine().Scaled(0.5);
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

}  // namespace

int main(int argc, char** argv) {
  int rounds = 3, threads = 2;
  for (int i = 1; i < argc; ++i) {
    if (std::sscanf(argv[i], "--rounds=%d", &rounds) == 1) continue;
    if (std::sscanf(argv[i], "--threads=%d", &threads) == 1) continue;
    std::fprintf(stderr, "usage: %s [--rounds=N] [--threads=N]\n", argv[0]);
    return 2;
  }
  torch::set_num_threads(threads);
  torch::manual_seed(1);
  std::mt19937 rng(1);
  const FrameGeometry a = SyntheticFrame(0.0), b = SyntheticFrame(0.08);
  const int width = a.camera.width(), height = a.camera.height();

  don::model::ModelConfig config;  // ResNet-34, dilated stride 8
  config.descriptor_dim = 16;
  don::model::DescriptorNet net(config);
  net->train();
  torch::optim::Adam adam(net->parameters(), torch::optim::AdamOptions(1e-4).weight_decay(1e-4));
  const torch::Tensor images = torch::randint(0, 255, {2, height, width, 3}, torch::kUInt8);

  torch::Tensor da = torch::randn({16, height, width}, torch::requires_grad());
  torch::Tensor db = torch::randn({16, height, width}, torch::requires_grad());
  don::training::CorrespondenceOptions correspondence;
  correspondence.max_samples = 10000;
  don::training::LossOptions loss;  // contrastive, hard-negative scaling, margins 0.5

  double best_supervision = 1e18, best_step = 1e18;
  int64_t matches = 0;
  for (int round = 0; round < rounds + 1; ++round) {  // round 0 warms up
    auto t0 = Clock::now();
    auto found = don::training::FindCorrespondences(a, b, correspondence, &rng);
    if (!found.ok()) {
      std::fprintf(stderr, "correspondences: %s\n", found.status().ToString().c_str());
      return 1;
    }
    don::training::PairSupervision s;
    std::vector<int64_t> fa(found->flat_a.begin(), found->flat_a.end()),
        fb(found->flat_b.begin(), found->flat_b.end());
    s.matches_a = torch::tensor(fa, torch::kInt64);
    s.matches_b = torch::tensor(fb, torch::kInt64);
    s.masked_pool_b = Pool(b.mask, true, 75, &rng);
    s.background_pool_b = Pool(b.mask, false, 75, &rng);
    auto terms = don::training::PairLoss(da, db, s, loss);
    terms.total.backward();
    auto t1 = Clock::now();
    matches = s.matches_a.size(0);

    auto t2 = Clock::now();
    const torch::Tensor out = net->forward(net->NormalizeImages(images));
    const torch::Tensor step_loss = out.pow(2).mean();
    adam.zero_grad();
    step_loss.backward();
    adam.step();
    auto t3 = Clock::now();
    if (round == 0) continue;
    best_supervision = std::min(best_supervision, Ms(t0, t1));
    best_step = std::min(best_step, Ms(t2, t3));
    std::printf("round %d: supervision %.1f ms (%lld matches x 150 non-matches), R34 320x240 step "
                "%.1f ms\n",
                round, Ms(t0, t1), static_cast<long long>(matches), Ms(t2, t3));
  }
  std::printf("RESULT supervision_ms=%.1f r34_320_step_ms=%.1f ratio=%.4f matches=%lld "
              "nonmatches_per_match=150 dim=16 threads=%d\n",
              best_supervision, best_step, best_supervision / best_step,
              static_cast<long long>(matches), threads);
  return 0;
}
