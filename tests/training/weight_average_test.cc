#include "core/training/weight_average.h"

#include <torch/torch.h>

#include <filesystem>
#include <fstream>
#include <string>

#include "core/model/descriptor_net.h"
#include "gtest/gtest.h"

namespace don::training {
namespace {
namespace fs = std::filesystem;

model::DescriptorNet TinyNet() {
  model::ModelConfig config;
  config.backbone = model::Backbone::kResNet18;
  config.descriptor_dim = 3;
  return model::DescriptorNet(config);
}

// Every floating-point parameter and buffer set to `value`.
void Fill(model::DescriptorNet& net, double value) {
  torch::NoGradGuard no_grad;
  for (auto& p : net->parameters()) p.fill_(value);
  for (auto& b : net->buffers()) {
    if (b.is_floating_point()) b.fill_(value);
  }
}

TEST(WeightAverageTest, AveragedStepsAreTheMultiplesInTheRunsLastFraction) {
  // cpu-default's 9,000 steps, the last 20%, every 250: steps 7250..9000.
  EXPECT_FALSE(IsAveragedStep(7000, 9000, 0.2, 250));
  EXPECT_FALSE(IsAveragedStep(7200, 9000, 0.2, 250));
  EXPECT_TRUE(IsAveragedStep(7250, 9000, 0.2, 250));
  EXPECT_FALSE(IsAveragedStep(7251, 9000, 0.2, 250));
  EXPECT_TRUE(IsAveragedStep(9000, 9000, 0.2, 250));
  EXPECT_FALSE(IsAveragedStep(9250, 9000, 0.2, 250));
  // A short run: only its last step qualifies; off when the fraction is 0.
  EXPECT_TRUE(IsAveragedStep(1000, 1000, 0.2, 250));
  EXPECT_FALSE(IsAveragedStep(750, 1000, 0.2, 250));
  EXPECT_FALSE(IsAveragedStep(9000, 9000, 0.0, 250));
  EXPECT_TRUE(IsAveragedStep(1, 6, 1.0, 1));
}

TEST(WeightAverageTest, AppliesTheMeanOfParametersAndStatisticsNotStepCounts) {
  model::DescriptorNet net = TinyNet();
  WeightAverage average;
  EXPECT_EQ(average.ApplyTo(net).code(), absl::StatusCode::kFailedPrecondition);
  Fill(net, 1.0);
  average.Add(net);
  Fill(net, 4.0);
  average.Add(net);
  EXPECT_EQ(average.count(), 2);

  model::DescriptorNet target = TinyNet();
  torch::Tensor steps;
  for (const auto& item : target->named_buffers()) {
    if (!item.value().is_floating_point()) {
      item.value().fill_(7);
      steps = item.value();
    }
  }
  ASSERT_TRUE(steps.defined()) << "BatchNorm's num_batches_tracked buffer";
  ASSERT_TRUE(average.ApplyTo(target).ok());
  for (const auto& p : target->parameters()) {
    EXPECT_NEAR(p.min().item<double>(), 2.5, 1e-6);
    EXPECT_NEAR(p.max().item<double>(), 2.5, 1e-6);
  }
  for (const auto& b : target->buffers()) {
    if (b.is_floating_point()) {
      EXPECT_NEAR(b.min().item<double>(), 2.5, 1e-6);
    } else {
      EXPECT_EQ(b.max().item<int64_t>(), 7);  // the last step's, not averaged
    }
  }
}

TEST(WeightAverageTest, SavedSumResumesForTheSameRunLengthOnly) {
  const fs::path dir =
      fs::temp_directory_path() / ("don_weight_average_" + std::to_string(getpid()));
  fs::create_directories(dir);
  model::DescriptorNet net = TinyNet();
  WeightAverage average;
  Fill(net, 2.0);
  average.Add(net);
  Fill(net, 3.0);
  average.Add(net);
  const std::string path = (dir / "weight_average.pt").string();
  ASSERT_TRUE(average.Save(path, 9000).ok());

  WeightAverage loaded;
  ASSERT_TRUE(loaded.Load(path, 9000).ok());
  EXPECT_EQ(loaded.count(), 2);
  Fill(net, 5.0);
  loaded.Add(net);
  model::DescriptorNet target = TinyNet();
  ASSERT_TRUE(loaded.ApplyTo(target).ok());
  EXPECT_NEAR(target->parameters()[0].mean().item<double>(), 10.0 / 3, 1e-6);

  // Saved for a 9,000-step run, resumed as a longer one: its averaged steps are others.
  WeightAverage other;
  ASSERT_TRUE(other.Load(path, 12000).ok());
  EXPECT_EQ(other.count(), 0);

  {
    std::ofstream broken(dir / "broken.pt");
    broken << "not a tensor file";
  }
  EXPECT_EQ(other.Load((dir / "broken.pt").string(), 9000).code(), absl::StatusCode::kDataLoss);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace don::training
