#include "core/training/trainer.h"

#include <torch/torch.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "core/model/descriptor_model.h"
#include "core/model/descriptor_net.h"
#include "core/training/loss.h"
#include "gtest/gtest.h"
#include "tests/training/test_scenes.h"

namespace don::training {
namespace {
namespace fs = std::filesystem;

TEST(LossTest, ContrastiveMatchesHandComputedValues) {
  // D = 1, a 1 x 4 image: descriptors 0, 0.1, 1.0, 0.3 (flat indices 0..3).
  const torch::Tensor da = torch::tensor({0.f, 0.1f, 1.0f, 0.3f}).reshape({1, 1, 4});
  const torch::Tensor db = torch::tensor({0.2f, 0.1f, 0.9f, 0.0f}).reshape({1, 1, 4});
  PairSupervision s;
  s.matches_a = torch::tensor({0, 2}, torch::kInt64);
  s.matches_b = torch::tensor({0, 2}, torch::kInt64);
  s.masked_pool_b = torch::tensor({3}, torch::kInt64);      // descriptor 0.0 at u = 3
  s.background_pool_b = torch::tensor({1}, torch::kInt64);  // descriptor 0.1 at u = 1
  LossOptions o;
  o.exclusion_radius_px = 0.5;
  const LossTerms t = PairLoss(da, db, s, o);
  // match: ((0 - 0.2)^2 + (1.0 - 0.9)^2) / 2 = 0.025
  EXPECT_NEAR(t.match, 0.025, 1e-6);
  // masked: match 0 (a=0) vs pool 0.0: d=0 -> (0.5)^2 = 0.25; match 2 (a=1.0): d=1 > margin.
  // One hard negative -> 0.25 / 1.
  EXPECT_NEAR(t.masked_nonmatch, 0.25, 1e-5);
  // background: a=0 vs 0.1: d=0.1 -> 0.16; a=1.0 vs 0.1: d=0.9 -> 0. -> 0.16 / 1
  EXPECT_NEAR(t.background_nonmatch, 0.16, 1e-5);
  EXPECT_NEAR(t.hard_negative_rate, 0.5, 1e-9);
  EXPECT_NEAR(t.total.item<double>(), 0.025 + 0.25 + 0.16, 1e-5);
  // Without hard-negative scaling the sums are divided by all (2) terms.
  o.hard_negative_scaling = false;
  const LossTerms u = PairLoss(da, db, s, o);
  EXPECT_NEAR(u.masked_nonmatch, 0.125, 1e-5);
  EXPECT_NEAR(u.background_nonmatch, 0.08, 1e-5);
  // A pool pixel at the true match's location is not a non-match of it.
  s.masked_pool_b = torch::tensor({0}, torch::kInt64);
  o.hard_negative_scaling = true;
  o.exclusion_radius_px = 0.5;
  const LossTerms v = PairLoss(da, db, s, o);
  // Only match 2 (a = 1.0) is compared with b(0) = 0.2: d = 0.8 > 0.5 -> no term.
  EXPECT_NEAR(v.masked_nonmatch, 0.0, 1e-9);
}

TEST(LossTest, NtXentPrefersTheTrueMatchAndHasGradients) {
  torch::manual_seed(0);
  const torch::Tensor db = torch::randn({8, 6, 5});
  torch::Tensor da = db.clone().requires_grad_(true);  // A equals B: perfect descriptors
  PairSupervision s;
  s.matches_a = torch::arange(0, 30, torch::kInt64);
  s.matches_b = torch::arange(0, 30, torch::kInt64);
  LossOptions o;
  o.type = LossType::kPixelwiseNtXent;
  o.temperature = 0.05;
  const LossTerms good = PairLoss(da, db, s, o);
  s.matches_b = (torch::arange(0, 30, torch::kInt64) + 7).remainder(30);  // wrong targets
  const LossTerms bad = PairLoss(da, db, s, o);
  EXPECT_LT(good.total.item<double>(), bad.total.item<double>());
  EXPECT_LT(good.hard_negative_rate, 0.05);
  bad.total.backward();
  EXPECT_GT(da.grad().abs().sum().item<double>(), 0.0);
}

// The dense definition of the pixelwise NT-Xent (cross entropy over [true match, pool pixels] /
// T, pool pixels within the exclusion radius of the true match masked out), for comparison.
torch::Tensor DenseNtXent(const torch::Tensor& da, const torch::Tensor& db,
                          const PairSupervision& s, const LossOptions& o, double* hard_rate) {
  namespace F = torch::nn::functional;
  const int64_t dim = da.size(0), width = db.size(2);
  const torch::Tensor fa = F::normalize(da.reshape({dim, -1}), F::NormalizeFuncOptions().dim(0));
  const torch::Tensor fb = F::normalize(db.reshape({dim, -1}), F::NormalizeFuncOptions().dim(0));
  const torch::Tensor qa = fa.index_select(1, s.matches_a).t();
  const torch::Tensor positive = (qa * fb.index_select(1, s.matches_b).t()).sum(1, true);
  const torch::Tensor pool = torch::cat({s.masked_pool_b, s.background_pool_b});
  const torch::Tensor negatives = torch::mm(qa, fb.index_select(1, pool));
  const torch::Tensor du = pool.remainder(width).unsqueeze(0) - s.matches_b.remainder(width).unsqueeze(1);
  const torch::Tensor dv = pool.div(width, "floor").unsqueeze(0) -
                           s.matches_b.div(width, "floor").unsqueeze(1);
  const torch::Tensor valid =
      (du * du + dv * dv).to(torch::kFloat) > o.exclusion_radius_px * o.exclusion_radius_px;
  const torch::Tensor logits = torch::cat(
      {positive, negatives.masked_fill(valid.logical_not(), -1e9 * o.temperature)}, 1);
  *hard_rate = ((negatives > positive) & valid).sum().item<double>() / valid.sum().item<double>();
  return F::cross_entropy(logits / o.temperature,
                          torch::zeros({s.matches_a.size(0)}, torch::kInt64));
}

TEST(LossTest, NtXentEqualsTheDenseDefinitionWithExclusionsInBothLayouts) {
  torch::manual_seed(3);
  const int64_t dim = 6, height = 12, width = 10, pixels = height * width;
  PairSupervision s;
  s.matches_a = torch::randint(pixels, {40}, torch::kInt64);
  s.matches_b = torch::randint(pixels, {40}, torch::kInt64);
  // Pools with repeated pixels and pixels next to true matches, so that exclusions occur.
  s.masked_pool_b = torch::cat({torch::randint(pixels, {30}, torch::kInt64),
                                s.matches_b.slice(0, 0, 5), (s.matches_b.slice(0, 5, 10) + 1) % pixels});
  s.background_pool_b = torch::cat({torch::randint(pixels, {20}, torch::kInt64),
                                    s.masked_pool_b.slice(0, 0, 4)});
  LossOptions o;
  o.type = LossType::kPixelwiseNtXent;
  o.temperature = 0.07;
  o.local_negatives = 0;
  o.exclusion_radius_px = 2.0;
  for (bool channels_last : {false, true}) {
    const torch::Tensor base = torch::randn({2, dim, height, width});
    const torch::Tensor batch =
        channels_last ? base.contiguous(at::MemoryFormat::ChannelsLast) : base;
    torch::Tensor fast_input = batch.clone().requires_grad_(true);
    torch::Tensor dense_input = base.clone().requires_grad_(true);
    const LossTerms terms = PairLoss(fast_input[0], fast_input[1], s, o);
    double dense_hard = 0;
    const torch::Tensor dense = DenseNtXent(dense_input[0], dense_input[1], s, o, &dense_hard);
    EXPECT_NEAR(terms.total.item<double>(), dense.item<double>(), 1e-5) << channels_last;
    EXPECT_NEAR(terms.match, dense.item<double>(), 1e-5);
    EXPECT_NEAR(terms.hard_negative_rate, dense_hard, 1e-6);
    terms.total.backward();
    dense.backward();
    EXPECT_LT((fast_input.grad() - dense_input.grad()).abs().max().item<double>(), 1e-5);
  }
}

TEST(LossTest, CrossObjectMatchesHandComputedValuesAndPushesObjectsApart) {
  // D = 1: object pixels of A at 0 and 0.4, of B at 0.2 and 2.0; margin 0.5.
  const torch::Tensor da = torch::tensor({0.f, 0.4f, 9.f}).reshape({1, 1, 3});
  const torch::Tensor db = torch::tensor({0.2f, 2.0f, 9.f}).reshape({1, 1, 3});
  const torch::Tensor pa = torch::tensor({0, 1}, torch::kInt64);
  const torch::Tensor pb = torch::tensor({0, 1}, torch::kInt64);
  // Pairs: |0-0.2| = 0.2 -> 0.09; |0-2| -> 0; |0.4-0.2| = 0.2 -> 0.09; |0.4-2| -> 0.
  const LossTerms t = CrossObjectLoss(da, db, pa, pb, 0.5, true);
  EXPECT_NEAR(t.cross_object, 0.18 / 2, 1e-5);  // two hard negatives
  EXPECT_NEAR(t.hard_negative_rate, 0.5, 1e-9);
  const LossTerms u = CrossObjectLoss(da, db, pa, pb, 0.5, false);
  EXPECT_NEAR(u.cross_object, 0.18 / 4, 1e-5);  // all four pairs
  // Minimising it on free descriptors separates the two objects beyond the margin.
  torch::manual_seed(0);
  torch::Tensor a = (torch::randn({4, 8, 8}) * 0.01).requires_grad_(true);
  torch::Tensor b = (torch::randn({4, 8, 8}) * 0.01).requires_grad_(true);
  const torch::Tensor all = torch::arange(0, 64, torch::kInt64);
  const LossTerms start = CrossObjectLoss(a, b, all, all, 0.5, true);
  EXPECT_GT(start.hard_negative_rate, 0.99);
  torch::optim::Adam adam({a, b}, 0.02);
  for (int i = 0; i < 300; ++i) {
    adam.zero_grad();
    CrossObjectLoss(a, b, all, all, 0.5, true).total.backward();
    adam.step();
  }
  const LossTerms end = CrossObjectLoss(a, b, all, all, 0.5, true);
  EXPECT_LT(end.hard_negative_rate, 0.02);
  EXPECT_LT(end.cross_object, 0.1 * start.cross_object);
}

class TrainerTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    root_ = new fs::path(fs::temp_directory_path() / ("don_trainer_test_" + std::to_string(getpid())));
    fs::remove_all(*root_);
    scenes_ = new std::vector<fs::path>(testing::MakeProcessedScenes(*root_, 2, 0.1));
  }
  static void TearDownTestSuite() {
    fs::remove_all(*root_);
    delete root_;
    delete scenes_;
  }
  TrainerOptions TinyOptions(const std::string& name) const {
    TrainerOptions o;
    o.scenes = *scenes_;
    o.output_dir = *root_ / name;
    o.dataset.image_width = 64;
    o.dataset.image_height = 48;
    o.dataset.min_pair_distance_m = 0.05;
    o.model.backbone = model::Backbone::kResNet18;
    o.model.descriptor_dim = 3;
    o.steps = 6;
    o.pairs_per_step = 2;
    o.matches_per_pair = 200;
    o.checkpoint_every = 2;
    o.seed = 3;
    return o;
  }
  static fs::path* root_;
  static std::vector<fs::path>* scenes_;
};
fs::path* TrainerTest::root_ = nullptr;
std::vector<fs::path>* TrainerTest::scenes_ = nullptr;

TEST_F(TrainerTest, TrainsWritesModelAndResumesFromCheckpoint) {
  ASSERT_EQ(scenes_->size(), 2u);
  TrainerOptions o = TinyOptions("run");
  int reports = 0;
  double hard_negative_rate = -1;
  auto result = Train(o, [&](const TrainingProgress& p) {
    ++reports;
    hard_negative_rate = p.hard_negative_rate;
    EXPECT_GT(p.matches_per_pair, 0);
    EXPECT_EQ(p.total_steps, 6);
    return true;
  });
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->steps, 6);
  EXPECT_EQ(reports, 6);
  EXPECT_GE(hard_negative_rate, 0.0);
  EXPECT_LE(hard_negative_rate, 1.0);
  for (const char* file : {"model.pt", "config.yaml", "training_log.csv", "descriptor_stats.yaml"}) {
    EXPECT_TRUE(fs::exists(o.output_dir / file)) << file;
  }
  // Asking for more steps resumes from the step-6 checkpoint.
  o.steps = 8;
  auto resumed = Train(o);
  ASSERT_TRUE(resumed.ok()) << resumed.status();
  EXPECT_EQ(resumed->resumed_from_step, 6);
  EXPECT_EQ(resumed->steps, 8);
}

// Fine-tuning (issue 29's pretrained base): --init starts from the file's weights, only when
// its network is the one the options ask for.
TEST_F(TrainerTest, StartsFromInitialWeightsOfTheSameNetworkOnly) {
  TrainerOptions base = TinyOptions("init_base");
  ASSERT_TRUE(Train(base).ok());
  const std::string base_file = (base.output_dir / "model.pt").string();
  // One step with a learning rate of 1e-12: the weights stay where they started.
  auto parameter_distance = [&](const fs::path& dir) {
    auto a = model::LoadDescriptorNet(base_file);
    auto b = model::LoadDescriptorNet((dir / "model.pt").string());
    EXPECT_TRUE(a.ok() && b.ok());
    const std::vector<torch::Tensor> pa = (*a)->parameters(), pb = (*b)->parameters();
    EXPECT_EQ(pa.size(), pb.size());
    double largest = 0;
    for (size_t i = 0; i < pa.size() && i < pb.size(); ++i) {
      largest = std::max(largest, (pa[i] - pb[i]).abs().max().item<double>());
    }
    return largest;
  };
  TrainerOptions fine = TinyOptions("init_fine");
  fine.initial_weights = base_file;
  fine.steps = 1;
  fine.learning_rate = 1e-12;
  ASSERT_TRUE(Train(fine).ok());
  TrainerOptions fresh = TinyOptions("init_fresh");
  fresh.seed = 4;  // another fresh network
  fresh.steps = 1;
  fresh.learning_rate = 1e-12;
  ASSERT_TRUE(Train(fresh).ok());
  EXPECT_LT(parameter_distance(fine.output_dir), 1e-6);
  EXPECT_GT(parameter_distance(fresh.output_dir), 1e-2);
  std::ifstream config(fine.output_dir / "config.yaml");
  std::stringstream text;
  text << config.rdbuf();
  EXPECT_NE(text.str().find("initial_weights: " + base_file), std::string::npos) << text.str();

  TrainerOptions other_dim = TinyOptions("init_other_dim");
  other_dim.initial_weights = base_file;
  other_dim.model.descriptor_dim = 4;
  const auto refused = Train(other_dim);
  ASSERT_FALSE(refused.ok());
  EXPECT_EQ(refused.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(refused.status().message().find("D=3"), std::string::npos) << refused.status();
  TrainerOptions missing = TinyOptions("init_missing");
  missing.initial_weights = (*root_ / "no_such_model.pt").string();
  const auto not_there = Train(missing);
  ASSERT_FALSE(not_there.ok());
  EXPECT_NE(not_there.status().message().find("no_such_model.pt"), std::string::npos)
      << not_there.status();
}

// Quality of mixed precision (issue 28, done-when 3, the fast version): the same short
// fixed-seed run of the cpu-default network and loss in fp32 and in bf16 reaches a similar loss.
TEST_F(TrainerTest, Bf16TrainsToTheLossOfFp32) {
  if (!model::CpuSupportsBf16()) GTEST_SKIP() << "this CPU has no bf16 (it would run fp32)";
  std::vector<double> final_losses;
  for (model::Precision precision : {model::Precision::kFp32, model::Precision::kBf16}) {
    TrainerOptions o = TinyOptions(std::string("precision_") + model::PrecisionName(precision));
    o.model.decoder = model::Decoder::kFpn;
    o.model.fpn_channels = 16;
    o.model.descriptor_dim = 8;
    o.model.normalize_descriptors = true;
    o.model.precision = precision;
    o.loss.type = "ntxent";
    o.loss.temperature = 0.07;
    o.loss.local_negatives = 0;
    o.loss.exclusion_radius_px = 3.0;
    o.masked_nonmatches = 128;
    o.background_nonmatches = 64;
    o.learning_rate = 1e-3;
    o.steps = 16;
    o.checkpoint_every = 100;
    std::vector<double> losses;
    auto result = Train(o, [&](const TrainingProgress& p) {
      losses.push_back(p.loss);
      return true;
    });
    ASSERT_TRUE(result.ok()) << result.status();
    ASSERT_EQ(losses.size(), 16u);
    // The mean of the last 4 steps (one step's loss is noisy), and it learned something.
    double last = 0;
    for (size_t i = losses.size() - 4; i < losses.size(); ++i) last += losses[i] / 4;
    EXPECT_LT(last, losses[0]) << model::PrecisionName(precision);
    final_losses.push_back(last);
    std::ifstream config(o.output_dir / "config.yaml");
    std::stringstream text;
    text << config.rdbuf();
    EXPECT_NE(text.str().find(std::string("precision: ") + model::PrecisionName(precision)),
              std::string::npos);
  }
  EXPECT_NEAR(final_losses[1], final_losses[0], 0.1 * final_losses[0])
      << "fp32 " << final_losses[0] << ", bf16 " << final_losses[1];
}

TEST_F(TrainerTest, SyntheticWarpedPairsAndColourJitterTrain) {
  TrainerOptions o = TinyOptions("synthetic");
  o.steps = 3;
  o.synthetic_pair_probability = 1.0;
  o.colour_jitter = 0.3;
  o.loss.type = "ntxent";
  double matches = 0;
  auto result = Train(o, [&](const TrainingProgress& p) {
    matches = p.matches_per_pair;
    EXPECT_TRUE(std::isfinite(p.loss)) << p.step;
    return true;
  });
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_GT(matches, 50);  // warped pairs yield matches by construction
}

// Crops (TrainerOptions::crop_width): the network trains on windows of the training-resolution
// images, keeps matches in both windows, records the crop, and describes whole images after.
TEST_F(TrainerTest, TrainsOnCropsAndDescribesWholeImages) {
  TrainerOptions o = TinyOptions("crops");
  o.crop_width = 48;
  o.crop_height = 36;
  o.steps = 3;
  o.loss.type = "ntxent";
  std::vector<double> matches;
  auto result = Train(o, [&](const TrainingProgress& p) {
    matches.push_back(p.matches_per_pair);
    EXPECT_TRUE(std::isfinite(p.loss)) << p.step;
    return true;
  });
  ASSERT_TRUE(result.ok()) << result.status();
  ASSERT_EQ(matches.size(), 3u);
  for (double m : matches) {
    EXPECT_GE(m, 50);   // pairs with fewer matches left in the windows are drawn again
    EXPECT_LE(m, 200);  // matches_per_pair before the crop
  }
  std::ifstream config(o.output_dir / "config.yaml");
  std::stringstream text;
  text << config.rdbuf();
  EXPECT_NE(text.str().find("image_width: 64"), std::string::npos);
  EXPECT_NE(text.str().find("crop_width: 48"), std::string::npos);
  auto net = model::LoadDescriptorNet((o.output_dir / "model.pt").string());
  ASSERT_TRUE(net.ok()) << net.status();
  torch::NoGradGuard no_grad;
  (*net)->eval();
  const torch::Tensor d = (*net)->forward(torch::zeros({1, 3, 48, 64}));
  EXPECT_EQ(d.size(2), 48);
  EXPECT_EQ(d.size(3), 64);

  for (auto [w, h] : {std::pair{80, 60}, std::pair{48, 0}, std::pair{8, 6}}) {
    TrainerOptions bad = TinyOptions("bad_crop");
    bad.crop_width = w;
    bad.crop_height = h;
    const auto status = Train(bad).status();
    EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument) << w << "x" << h;
    EXPECT_NE(status.message().find("crop"), std::string::npos) << status;
  }
}

TEST_F(TrainerTest, CrossObjectAndSyntheticMultiObjectPairsTrainWithSceneLabels) {
  TrainerOptions o = TinyOptions("multi");
  o.steps = 6;
  o.pairs_per_step = 3;
  o.cross_object_probability = 0.4;
  o.synthetic_multi_object_probability = 0.4;
  // Without labels there is no way to know the scenes show different objects.
  auto unlabelled = Train(o);
  EXPECT_EQ(unlabelled.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_NE(unlabelled.status().message().find("labelled"), std::string::npos)
      << unlabelled.status().message();
  EXPECT_NE(unlabelled.status().message().find("(no label)"), std::string::npos);
  o.dataset.scene_labels = {"box"};
  EXPECT_EQ(Train(o).status().code(), absl::StatusCode::kInvalidArgument);  // 1 label, 2 scenes
  // Two scenes labelled with one object: still no pair of different objects.
  o.dataset.scene_labels = {"box", "box"};
  EXPECT_EQ(Train(o).status().code(), absl::StatusCode::kFailedPrecondition);

  o.dataset.scene_labels = {"red_box", "blue_box"};
  int cross = 0, synthetic = 0;
  double cross_loss = 0;
  auto result = Train(o, [&](const TrainingProgress& p) {
    cross += p.cross_object_pairs;
    synthetic += p.synthetic_multi_object_pairs;
    cross_loss += p.cross_object_loss;
    EXPECT_TRUE(std::isfinite(p.loss)) << p.step;
    EXPECT_GE(p.hard_negative_rate, 0.0);
    return true;
  });
  ASSERT_TRUE(result.ok()) << result.status();
  // 18 pairs at 0.4 / 0.4 / 0.2: each type shows up (seeded, so this is deterministic).
  EXPECT_GT(cross, 0);
  EXPECT_GT(synthetic, 0);
  EXPECT_LT(cross + synthetic, 18);
  EXPECT_GT(cross_loss, 0.0);
  std::ifstream config(o.output_dir / "config.yaml");
  const std::string text((std::istreambuf_iterator<char>(config)), {});
  EXPECT_NE(text.find("cross_object_probability: 0.4"), std::string::npos) << text;
}

TEST_F(TrainerTest, SyntheticMultiObjectPairsTrainOnCrops) {
  // Every pair synthetic, on crops: the windows are placed over each image's own object, not
  // over its union with the pasted one (whose box can outgrow the window and leave too few
  // matches inside it, pair after pair).
  TrainerOptions o = TinyOptions("multi_crop");
  o.steps = 6;
  o.pairs_per_step = 3;
  o.synthetic_multi_object_probability = 1.0;
  o.crop_width = 32;
  o.crop_height = 24;
  o.dataset.scene_labels = {"red_box", "blue_box"};
  int synthetic = 0;
  auto result = Train(o, [&](const TrainingProgress& p) {
    synthetic += p.synthetic_multi_object_pairs;
    EXPECT_TRUE(std::isfinite(p.loss)) << p.step;
    EXPECT_GE(p.matches_per_pair, 50) << p.step;
    return true;
  });
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_GT(synthetic, 0);
}

TEST_F(TrainerTest, CropsSmallerThanTheObjectKeepEnoughMatches) {
  // 20x16 windows of 64x48 images: the box is larger than the window, so windows drawn on
  // their own would often show different parts of it in A and B; B's window then follows A's
  // matches, and every pair keeps at least 50 matches without being drawn again 20 times.
  TrainerOptions o = TinyOptions("small_crop");
  o.steps = 8;
  o.pairs_per_step = 3;
  o.crop_width = 20;
  o.crop_height = 16;
  auto result = Train(o, [&](const TrainingProgress& p) {
    EXPECT_TRUE(std::isfinite(p.loss)) << p.step;
    EXPECT_GE(p.matches_per_pair, 50) << p.step;
    return true;
  });
  ASSERT_TRUE(result.ok()) << result.status();
}

TEST_F(TrainerTest, CrossInstancePairsTrainAndWriteCanonicalFrames) {
  TrainerOptions o = TinyOptions("cross_instance");
  o.steps = 4;
  o.pairs_per_step = 2;
  o.cross_instance_probability = 0.6;
  EXPECT_EQ(Train(o).status().code(), absl::StatusCode::kFailedPrecondition);  // no labels
  o.dataset.scene_labels = {"red_box", "blue_box"};
  int cross_instance = 0;
  double matches = 0;
  auto result = Train(o, [&](const TrainingProgress& p) {
    cross_instance += p.cross_instance_pairs;
    matches += p.matches_per_pair;
    EXPECT_TRUE(std::isfinite(p.loss)) << p.step;
    return true;
  });
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_GT(cross_instance, 0);  // 8 pairs at 0.6 (seeded)
  EXPECT_LT(cross_instance, 8);
  EXPECT_GT(matches, 50);
  std::ifstream frames(o.output_dir / "canonical_frames.yaml");
  const std::string text((std::istreambuf_iterator<char>(frames)), {});
  EXPECT_NE(text.find("extent_m:"), std::string::npos) << text;
  EXPECT_NE(text.find("chamfer:"), std::string::npos) << text;

  o.cross_object_probability = 0.5;  // 0.5 + 0.6 > 1
  EXPECT_EQ(ValidateTrainerOptions(o).code(), absl::StatusCode::kInvalidArgument);
  o.cross_object_probability = 0;
  o.cross_instance_max_distance = 0;
  EXPECT_EQ(ValidateTrainerOptions(o).code(), absl::StatusCode::kInvalidArgument);
}

TEST_F(TrainerTest, CancelCheckpointsAndResumeFinishes) {
  TrainerOptions o = TinyOptions("cancel");
  auto cancelled = Train(o, [](const TrainingProgress& p) { return p.step < 3; });
  EXPECT_EQ(cancelled.status().code(), absl::StatusCode::kCancelled);
  auto finished = Train(o);
  ASSERT_TRUE(finished.ok()) << finished.status();
  EXPECT_EQ(finished->resumed_from_step, 3);
  EXPECT_EQ(finished->steps, 6);
}

TEST_F(TrainerTest, BadScenesFailNamingTheSceneAndProblem) {
  // A scene without masks (collected but not processed).
  const fs::path raw = *root_ / "raw_scene";
  fs::remove_all(raw);
  {
    auto log = scene::SceneLog::Create(raw, geometry::PinholeCamera::Carmine().Scaled(0.1)).value();
    cv::Mat rgb(48, 64, CV_8UC3, cv::Scalar(1, 2, 3)), depth(48, 64, CV_16UC1, cv::Scalar(500));
    ASSERT_TRUE(log.WriteFrame(0, rgb, depth, geometry::RigidTransform::Identity(), 0, true).ok());
  }
  TrainerOptions o = TinyOptions("bad");
  o.scenes = {raw};
  auto status = Train(o).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_NE(status.message().find("raw_scene"), std::string::npos) << status.message();
  EXPECT_NE(status.message().find("mask"), std::string::npos) << status.message();
  // Mismatched image sizes between scenes.
  const fs::path other = *root_ / "other_size";
  fs::remove_all(other);
  {
    auto log = scene::SceneLog::Create(other, geometry::PinholeCamera::Carmine().Scaled(0.2)).value();
    cv::Mat rgb(96, 128, CV_8UC3), depth(96, 128, CV_16UC1);
    ASSERT_TRUE(log.WriteFrame(0, rgb, depth, geometry::RigidTransform::Identity(), 0, true).ok());
  }
  o.scenes = {scenes_->front(), other};
  status = Train(o).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(status.message().find("other_size"), std::string::npos) << status.message();
  // No valid frame pair: frames never 5 m apart.
  o = TinyOptions("nopair");
  o.dataset.min_pair_distance_m = 5.0;
  status = Train(o).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_NE(status.message().find("no valid frame pair"), std::string::npos) << status.message();
}

TEST_F(TrainerTest, UnavailableDeviceFailsBeforeTraining) {
  TrainerOptions o = TinyOptions("device");
  o.model.device = "tpu";
  EXPECT_EQ(Train(o).status().code(), absl::StatusCode::kInvalidArgument);
  if (model::CheckDeviceAvailable("cuda").ok()) GTEST_SKIP() << "this build has a GPU";
  o.model.device = "cuda";
  const absl::Status status = Train(o).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_NE(status.message().find("'cuda'"), std::string::npos) << status.message();
  EXPECT_FALSE(fs::exists(o.output_dir / "model.pt"));
}

}  // namespace
}  // namespace don::training
