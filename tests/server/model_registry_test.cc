#include "server/model_registry.h"

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <thread>
#include <vector>

#include "gtest/gtest.h"
#include "server/log.h"

namespace don::server {
namespace {
namespace fs = std::filesystem;

class ModelRegistryTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    SetLoggingEnabled(false);
    root_ = new fs::path(fs::temp_directory_path() /
                         ("don_model_registry_test_" + std::to_string(getpid())));
    fs::create_directories(*root_);
    // Two small random networks (ResNet-18, D = 3 and D = 5), saved like trained ones.
    for (int dim : {3, 5}) {
      model::ModelConfig config;
      config.backbone = model::Backbone::kResNet18;
      config.descriptor_dim = dim;
      config.num_threads = 2;
      config.seed = dim;
      auto model = model::DescriptorModel::Create(config);
      ASSERT_TRUE(model.ok()) << model.status();
      fs::create_directories(*root_ / ("d" + std::to_string(dim)));
      ASSERT_TRUE(
          (*model)->Save((*root_ / ("d" + std::to_string(dim)) / "model.pt").string()).ok());
    }
  }
  static void TearDownTestSuite() {
    fs::remove_all(*root_);
    delete root_;
  }
  static ModelRegistry::Locator Locator() {
    return [](const std::string& id) -> absl::StatusOr<fs::path> {
      if (id == "not-ready")
        return absl::FailedPreconditionError("model: models/not-ready is not ready");
      const fs::path path = *root_ / id / "model.pt";
      if (!fs::exists(path)) return absl::NotFoundError("model: models/" + id + " not found");
      return path;
    };
  }
  static int64_t ModelBytes() {
    return static_cast<int64_t>(fs::file_size(*root_ / "d3" / "model.pt"));
  }
  static fs::path* root_;
};
fs::path* ModelRegistryTest::root_ = nullptr;

TEST_F(ModelRegistryTest, LoadsOnDemandAndServesFromMemoryAfterwards) {
  ModelRegistry registry({}, Locator());
  auto first = registry.Get("d3");
  ASSERT_TRUE(first.ok()) << first.status();
  EXPECT_EQ((*first)->config().descriptor_dim, 3);
  auto again = registry.Get("d3");
  ASSERT_TRUE(again.ok());
  EXPECT_EQ(first->get(), again->get());
  const ModelRegistryStats stats = registry.stats();
  EXPECT_EQ(stats.loads, 1);
  EXPECT_EQ(stats.hits, 1);
  EXPECT_EQ(stats.resident_models, 1);
  EXPECT_EQ(stats.resident_bytes, ModelBytes());
  cv::Mat rgb(24, 32, CV_8UC3, cv::Scalar(10, 200, 30));
  auto descriptors = (*again)->Compute(rgb);
  ASSERT_TRUE(descriptors.ok()) << descriptors.status();
  EXPECT_EQ(descriptors->type(), CV_32FC3);
  EXPECT_EQ(descriptors->rows, 24);
}

TEST_F(ModelRegistryTest, EvictsTheLeastRecentlyUsedModelOverTheBudget) {
  ModelRegistryOptions options;
  options.budget_bytes = ModelBytes() * 3 / 2;  // room for one model
  ModelRegistry registry(options, Locator());
  auto a = registry.Get("d3");
  ASSERT_TRUE(a.ok());
  ASSERT_TRUE(registry.Get("d5").ok());
  ModelRegistryStats stats = registry.stats();
  EXPECT_EQ(stats.resident_models, 1);
  EXPECT_EQ(stats.evictions, 1);
  // A caller still holding the evicted model can use it.
  EXPECT_TRUE((*a)->Compute(cv::Mat(16, 16, CV_8UC3, cv::Scalar(1, 2, 3))).ok());
  ASSERT_TRUE(registry.Get("d3").ok());  // loaded again
  stats = registry.stats();
  EXPECT_EQ(stats.loads, 3);
  EXPECT_EQ(stats.evictions, 2);
  // A budget below one model still keeps the model in use.
  options.budget_bytes = 1;
  ModelRegistry tiny(options, Locator());
  ASSERT_TRUE(tiny.Get("d3").ok());
  EXPECT_EQ(tiny.stats().resident_models, 1);
}

TEST_F(ModelRegistryTest, LocatorErrorsPassThroughAndEvictDropsTheModel) {
  ModelRegistry registry({}, Locator());
  EXPECT_EQ(registry.Get("nothing").status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(registry.Get("not-ready").status().code(), absl::StatusCode::kFailedPrecondition);
  ASSERT_TRUE(registry.Get("d3").ok());
  EXPECT_TRUE(registry.IsResident("d3"));
  EXPECT_FALSE(registry.LoadFailure("d3").has_value());
  registry.Evict("d3");
  EXPECT_FALSE(registry.IsResident("d3"));
  EXPECT_EQ(registry.stats().resident_models, 0);
  // A corrupt file is an error naming the model, and is not cached.
  fs::create_directories(*root_ / "bad");
  { std::ofstream(*root_ / "bad" / "model.pt") << "not a model"; }
  const absl::Status bad = registry.Get("bad").status();
  EXPECT_FALSE(bad.ok());
  EXPECT_NE(bad.message().find("models/bad"), std::string::npos) << bad;
  EXPECT_EQ(registry.stats().resident_models, 0);
  // ... and is remembered for the model's readiness (Model.ready) until the model is evicted.
  ASSERT_TRUE(registry.LoadFailure("bad").has_value());
  EXPECT_EQ(registry.LoadFailure("bad")->code(), bad.code());
  EXPECT_FALSE(registry.IsResident("bad"));
  registry.Evict("bad");
  EXPECT_FALSE(registry.LoadFailure("bad").has_value());
}

TEST_F(ModelRegistryTest, ConcurrentFirstCallsLoadOnce) {
  ModelRegistry registry({}, Locator());
  std::vector<std::thread> threads;
  std::atomic<int> ok{0};
  for (int i = 0; i < 4; ++i) {
    threads.emplace_back([&] {
      auto model = registry.Get("d5");
      if (model.ok() && (*model)->Compute(cv::Mat(16, 16, CV_8UC3, cv::Scalar(5, 5, 5))).ok()) ++ok;
    });
  }
  for (auto& thread : threads) thread.join();
  EXPECT_EQ(ok.load(), 4);
  EXPECT_EQ(registry.stats().loads, 1);
}

TEST_F(ModelRegistryTest, BatchedInferenceEqualsOneAtATimeAndBatchesConcurrentCalls) {
  std::mutex mutex;
  std::vector<int> batches;
  ModelRegistryOptions options;
  options.batching.max_batch = 4;
  options.batching.max_delay = std::chrono::milliseconds(200);  // the calls below fill it
  options.on_batch = [&](int size) {
    std::lock_guard<std::mutex> lock(mutex);
    batches.push_back(size);
  };
  ModelRegistry registry(options, Locator());
  auto model = registry.Get("d5");
  ASSERT_TRUE(model.ok()) << model.status();
  auto reference = model::DescriptorModel::Load((*root_ / "d5" / "model.pt").string(), 2);
  ASSERT_TRUE(reference.ok()) << reference.status();
  // Eight images of one size and two of another, from ten threads at once.
  std::vector<cv::Mat> images;
  for (int i = 0; i < 10; ++i) {
    cv::Mat rgb(i < 8 ? 24 : 40, i < 8 ? 32 : 48, CV_8UC3);
    cv::RNG(100 + i).fill(rgb, cv::RNG::UNIFORM, 0, 256);
    images.push_back(rgb);
  }
  std::vector<absl::StatusOr<cv::Mat>> results(images.size(), absl::UnknownError("not run"));
  std::vector<std::thread> threads;
  for (size_t i = 0; i < images.size(); ++i) {
    threads.emplace_back([&, i] { results[i] = (*model)->Compute(images[i]); });
  }
  for (std::thread& thread : threads) thread.join();
  for (size_t i = 0; i < images.size(); ++i) {
    ASSERT_TRUE(results[i].ok()) << results[i].status();
    const cv::Mat alone = (*reference)->Compute(images[i]).value();
    ASSERT_EQ(results[i]->size(), alone.size());
    const double scale = std::max(1.0, cv::norm(alone.reshape(1), cv::NORM_INF));
    EXPECT_LE(cv::norm(results[i]->reshape(1), alone.reshape(1), cv::NORM_INF), 1e-4 * scale)
        << "image " << i;
  }
  std::lock_guard<std::mutex> lock(mutex);
  int described = 0;
  for (int size : batches) {
    EXPECT_LE(size, 4);
    described += size;
  }
  EXPECT_EQ(described, 10);
  EXPECT_GT(*std::max_element(batches.begin(), batches.end()), 1) << "no call was batched";
  EXPECT_EQ((*model)->queue_depth(), 0);
}

TEST_F(ModelRegistryTest, ShutdownAnswersWaitingCallsAndRefusesNewOnes) {
  ModelRegistryOptions options;
  options.batching.max_batch = 2;
  options.batching.max_delay = std::chrono::seconds(1);  // a lone call waits this long
  ModelRegistry registry(options, Locator());
  auto model = registry.Get("d3");
  ASSERT_TRUE(model.ok()) << model.status();
  cv::Mat rgb(24, 32, CV_8UC3, cv::Scalar(10, 20, 30));
  absl::StatusOr<cv::Mat> waiting = absl::UnknownError("not run");
  const auto start = std::chrono::steady_clock::now();
  std::thread call([&] { waiting = (*model)->Compute(rgb); });
  while ((*model)->queue_depth() == 0 &&
         std::chrono::steady_clock::now() - start < std::chrono::milliseconds(500)) {
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  EXPECT_EQ((*model)->queue_depth(), 1) << "the call never waited for a batch";
  registry.Shutdown();
  call.join();
  EXPECT_EQ(waiting.status().code(), absl::StatusCode::kUnavailable) << waiting.status();
  EXPECT_LT(std::chrono::steady_clock::now() - start, std::chrono::milliseconds(900))
      << "the call waited for its batch instead of being answered";
  const auto later = registry.Get("d3");
  EXPECT_EQ(later.status().code(), absl::StatusCode::kUnavailable) << later.status();
  EXPECT_NE(later.status().message().find("shutting down"), std::string::npos);
  EXPECT_EQ((*model)->Compute(rgb).status().code(), absl::StatusCode::kUnavailable);
  registry.Shutdown();  // idempotent
}

}  // namespace
}  // namespace don::server
