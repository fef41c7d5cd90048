#include "core/eval/correspondence_eval.h"

#include <filesystem>

#include "gtest/gtest.h"
#include "tests/training/test_scenes.h"

namespace don::eval {
namespace {
namespace fs = std::filesystem;

TEST(MethodResultTest, MetricsByHand) {
  MethodResult m;
  m.errors_px = {1, 2, 4, 8, 50};
  EXPECT_DOUBLE_EQ(m.Median(), 4);
  EXPECT_DOUBLE_EQ(m.Mean(), 13);
  EXPECT_DOUBLE_EQ(m.Pck(3), 0.4);
  EXPECT_DOUBLE_EQ(m.Pck(10), 0.8);
  // PCK@k for k = 1..100: 0.2 (k=1), 0.4 (2..3), 0.6 (4..7), 0.8 (8..49), 1.0 (50..100).
  const double auc = (0.2 * 1 + 0.4 * 2 + 0.6 * 4 + 0.8 * 42 + 1.0 * 51) / 100;
  EXPECT_NEAR(m.AucPck(), auc, 1e-12);
  EXPECT_DOUBLE_EQ(m.FractionBelowNormalized(0.05, 800), 0.8);  // 40 px
}

TEST(CorrespondenceEvalTest, EvaluatesModelsAndBaselinesOnGroundTruthPairs) {
  const fs::path root = fs::temp_directory_path() / ("don_eval_test_" + std::to_string(getpid()));
  fs::remove_all(root);
  const auto scenes = training::testing::MakeProcessedScenes(root, 2, 0.25, 2.0);
  ASSERT_EQ(scenes.size(), 2u);
  model::ModelConfig config;
  config.backbone = model::Backbone::kResNet18;
  config.descriptor_dim = 3;
  auto untrained = model::DescriptorModel::Create(config);
  ASSERT_TRUE(untrained.ok()) << untrained.status();
  EvalOptions options;
  options.pairs = 4;
  options.queries_per_pair = 10;
  auto report = EvaluateCorrespondences({{"untrained", untrained->get(), 80}}, scenes, options);
  ASSERT_TRUE(report.ok()) << report.status();
  EXPECT_EQ(report->pairs, 4);
  EXPECT_GT(report->queries, 12);
  ASSERT_EQ(report->methods.size(), 3u);  // the model and two baselines
  for (const auto& m : report->methods) {
    EXPECT_EQ(static_cast<int>(m.errors_px.size()), report->queries) << m.method;
    EXPECT_GE(m.Median(), 0);
  }
  EXPECT_EQ(report->methods[0].fraction_closer.size(), report->methods[0].errors_px.size());
  EXPECT_NE(report->ResultLine().find("RESULT pairs=4"), std::string::npos);
  EXPECT_NE(report->Json().find("\"baseline mask centre\""), std::string::npos);
  // An unknown object is a clear error.
  options.object = "no_such_object";
  EXPECT_EQ(EvaluateCorrespondences({}, scenes, options).status().code(),
            absl::StatusCode::kInvalidArgument);
  fs::remove_all(root);
}

}  // namespace
}  // namespace don::eval
