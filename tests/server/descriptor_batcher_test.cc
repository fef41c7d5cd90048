#include "server/descriptor_batcher.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <future>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "gtest/gtest.h"

namespace don::server {
namespace {

using std::chrono::milliseconds;
using Clock = std::chrono::steady_clock;

double MillisecondsSince(Clock::time_point start) {
  return std::chrono::duration<double, std::milli>(Clock::now() - start).count();
}

// An image whose pixels all hold `value`, and the fake network's answer for it: a 1-channel
// float image of the same size holding value + 0.5 (so every caller can check it got its own).
cv::Mat Image(int value, int width = 8, int height = 6) {
  return cv::Mat(height, width, CV_8UC3, cv::Scalar(value, value, value));
}
float Answer(const cv::Mat& descriptors) { return descriptors.at<float>(0, 0); }

// A fake batch function that records every batch (sizes, image sizes, concurrency) and can be
// held inside a batch until released.
class FakeNetwork {
 public:
  explicit FakeNetwork(milliseconds per_batch = milliseconds(0)) : per_batch_(per_batch) {}

  DescriptorBatcher::BatchFunction Function() {
    return [this](const std::vector<cv::Mat>& rgbs) -> absl::StatusOr<std::vector<cv::Mat>> {
      const int running = ++running_;
      {
        std::lock_guard<std::mutex> lock(mutex_);
        max_running_ = std::max(max_running_, running);
        sizes_.push_back(static_cast<int>(rgbs.size()));
        for (const cv::Mat& rgb : rgbs) mixed_sizes_ |= rgb.size() != rgbs[0].size();
      }
      entered_.fetch_add(1);
      if (hold_) release_.wait();
      std::this_thread::sleep_for(per_batch_);
      --running_;
      if (!error_.ok()) return error_;
      std::vector<cv::Mat> out;
      for (const cv::Mat& rgb : rgbs) {
        out.emplace_back(rgb.size(), CV_32FC1, cv::Scalar(rgb.at<cv::Vec3b>(0, 0)[0] + 0.5));
      }
      return out;
    };
  }

  void Hold() {
    hold_ = true;
    release_ = release_promise_.get_future().share();
  }
  void Release() { release_promise_.set_value(); }
  void Fail(absl::Status error) { error_ = std::move(error); }
  // Waits until `count` batches have started.
  void AwaitEntered(int count) {
    while (entered_.load() < count) std::this_thread::sleep_for(milliseconds(1));
  }
  std::vector<int> sizes() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return sizes_;
  }
  int max_running() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return max_running_;
  }
  bool mixed_sizes() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return mixed_sizes_;
  }

 private:
  milliseconds per_batch_;
  std::atomic<int> running_{0};
  std::atomic<int> entered_{0};
  bool hold_ = false;
  std::promise<void> release_promise_;
  std::shared_future<void> release_;
  absl::Status error_;
  mutable std::mutex mutex_;
  std::vector<int> sizes_;
  int max_running_ = 0;
  bool mixed_sizes_ = false;
};

DescriptorBatcherOptions Options(int max_batch, milliseconds delay, int max_queue = 64) {
  DescriptorBatcherOptions options;
  options.max_batch = max_batch;
  options.max_delay = delay;
  options.max_queue = max_queue;
  return options;
}

// Calls Compute from `count` threads at once (image value = 10 + i) and returns the results.
std::vector<absl::StatusOr<cv::Mat>> ComputeConcurrently(DescriptorBatcher& batcher, int count,
                                                         int width = 8) {
  std::vector<absl::StatusOr<cv::Mat>> results(count, absl::UnknownError("not run"));
  std::vector<std::thread> threads;
  for (int i = 0; i < count; ++i) {
    threads.emplace_back([&, i] { results[i] = batcher.Compute(Image(10 + i, width)); });
  }
  for (std::thread& thread : threads) thread.join();
  return results;
}

TEST(DescriptorBatcherTest, GathersConcurrentCallsIntoBatchesUpToMaxBatch) {
  FakeNetwork network(milliseconds(20));
  std::atomic<int> observed{0};
  auto batcher = DescriptorBatcher::Create(Options(4, milliseconds(50)), network.Function(),
                                           [&](int size) { observed += size; });
  ASSERT_TRUE(batcher.ok()) << batcher.status();
  const auto results = ComputeConcurrently(**batcher, 16);
  for (int i = 0; i < 16; ++i) {
    ASSERT_TRUE(results[i].ok()) << results[i].status();
    EXPECT_FLOAT_EQ(Answer(*results[i]), 10 + i + 0.5f) << "call " << i;
  }
  const std::vector<int> sizes = network.sizes();
  EXPECT_EQ(*std::max_element(sizes.begin(), sizes.end()), 4);  // filled, never exceeded
  int images = 0;
  for (int size : sizes) images += size;
  EXPECT_EQ(images, 16);
  EXPECT_LT(sizes.size(), 16u);  // fewer forward passes than calls
  EXPECT_EQ(network.max_running(), 1);  // one forward pass at a time
  EXPECT_EQ(observed.load(), 16);
  EXPECT_EQ((*batcher)->stats().batches, static_cast<int64_t>(sizes.size()));
  EXPECT_EQ((*batcher)->stats().images, 16);
}

TEST(DescriptorBatcherTest, ImagesOfDifferentSizesRunInSeparateBatches) {
  FakeNetwork network(milliseconds(5));
  auto batcher = DescriptorBatcher::Create(Options(8, milliseconds(30)), network.Function());
  ASSERT_TRUE(batcher.ok());
  std::vector<absl::StatusOr<cv::Mat>> results(12, absl::UnknownError("not run"));
  std::vector<std::thread> threads;
  for (int i = 0; i < 12; ++i) {
    threads.emplace_back(
        [&, i] { results[i] = (*batcher)->Compute(Image(i, i % 2 == 0 ? 8 : 16)); });
  }
  for (std::thread& thread : threads) thread.join();
  for (int i = 0; i < 12; ++i) {
    ASSERT_TRUE(results[i].ok()) << results[i].status();
    EXPECT_EQ(results[i]->cols, i % 2 == 0 ? 8 : 16);
    EXPECT_FLOAT_EQ(Answer(*results[i]), i + 0.5f);
  }
  EXPECT_FALSE(network.mixed_sizes());
  EXPECT_GE(network.sizes().size(), 2u);
}

TEST(DescriptorBatcherTest, ALoneCallWaitsAtMostTheDelayAndAFullBatchNotAtAll) {
  FakeNetwork network;
  auto batcher = DescriptorBatcher::Create(Options(4, milliseconds(60)), network.Function());
  ASSERT_TRUE(batcher.ok());
  auto start = Clock::now();
  ASSERT_TRUE((*batcher)->Compute(Image(1)).ok());
  const double alone_ms = MillisecondsSince(start);
  EXPECT_GE(alone_ms, 55);   // waited for company...
  EXPECT_LT(alone_ms, 1000);  // ...for the delay, not longer

  // A full batch leaves at once even with a long delay.
  auto patient = DescriptorBatcher::Create(Options(4, milliseconds(900)), network.Function());
  ASSERT_TRUE(patient.ok());
  start = Clock::now();
  const auto results = ComputeConcurrently(**patient, 4);
  for (const auto& result : results) ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_LT(MillisecondsSince(start), 600);
  EXPECT_EQ(network.sizes().back(), 4);
}

TEST(DescriptorBatcherTest, AFullQueueIsResourceExhausted) {
  for (const int max_batch : {1, 4}) {
    SCOPED_TRACE(max_batch);
    FakeNetwork network;
    network.Hold();
    auto batcher =
        DescriptorBatcher::Create(Options(max_batch, milliseconds(0), 2), network.Function());
    ASSERT_TRUE(batcher.ok());
    // One call runs (held), two wait: the queue is full.
    auto running = std::async(std::launch::async, [&] { return (*batcher)->Compute(Image(1)); });
    network.AwaitEntered(1);
    std::vector<std::future<absl::StatusOr<cv::Mat>>> waiting;
    for (int i = 0; i < 2; ++i) {
      waiting.push_back(
          std::async(std::launch::async, [&, i] { return (*batcher)->Compute(Image(2 + i)); }));
    }
    while ((*batcher)->queue_depth() < 2) std::this_thread::sleep_for(milliseconds(1));
    const absl::StatusOr<cv::Mat> refused = (*batcher)->Compute(Image(9));
    ASSERT_EQ(refused.status().code(), absl::StatusCode::kResourceExhausted);
    EXPECT_NE(refused.status().message().find("2 calls wait"), std::string::npos)
        << refused.status();
    EXPECT_NE(refused.status().message().find("--descriptor_max_queue"), std::string::npos);
    EXPECT_EQ((*batcher)->stats().rejected, 1);
    network.Release();
    EXPECT_TRUE(running.get().ok());
    for (auto& call : waiting) EXPECT_TRUE(call.get().ok());
    EXPECT_EQ((*batcher)->queue_depth(), 0);
  }
}

TEST(DescriptorBatcherTest, ABatchErrorReachesEveryCallerAndABadImageNoOne) {
  for (const int max_batch : {1, 8}) {
    SCOPED_TRACE(max_batch);
    FakeNetwork network(milliseconds(10));
    network.Fail(absl::InternalError("descriptor network failed: out of memory"));
    auto batcher =
        DescriptorBatcher::Create(Options(max_batch, milliseconds(20)), network.Function());
    ASSERT_TRUE(batcher.ok());
    for (const auto& result : ComputeConcurrently(**batcher, 6)) {
      ASSERT_EQ(result.status().code(), absl::StatusCode::kInternal);
      EXPECT_NE(result.status().message().find("out of memory"), std::string::npos);
    }
    const size_t batches = network.sizes().size();
    const absl::StatusOr<cv::Mat> gray = (*batcher)->Compute(cv::Mat::zeros(6, 8, CV_8UC1));
    ASSERT_EQ(gray.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_NE(gray.status().message().find("1 channels"), std::string::npos) << gray.status();
    EXPECT_EQ(network.sizes().size(), batches);  // never reached the network
  }
}

TEST(DescriptorBatcherTest, AnExceptionOfTheNetworkIsInternalAndTheWorkerSurvives) {
  int calls = 0;
  auto batcher = DescriptorBatcher::Create(
      Options(4, milliseconds(0)),
      [&](const std::vector<cv::Mat>& rgbs) -> absl::StatusOr<std::vector<cv::Mat>> {
        if (calls++ == 0) throw std::runtime_error("bad_alloc-like failure");
        return std::vector<cv::Mat>(rgbs.size(), cv::Mat(6, 8, CV_32FC1, cv::Scalar(1)));
      });
  ASSERT_TRUE(batcher.ok());
  const absl::StatusOr<cv::Mat> thrown = (*batcher)->Compute(Image(1));
  ASSERT_EQ(thrown.status().code(), absl::StatusCode::kInternal);
  EXPECT_NE(thrown.status().message().find("bad_alloc-like failure"), std::string::npos);
  EXPECT_TRUE((*batcher)->Compute(Image(1)).ok());
}

TEST(DescriptorBatcherTest, ShutdownAnswersWaitingCallsAndDoesNotHang) {
  FakeNetwork network;
  network.Hold();
  auto batcher = DescriptorBatcher::Create(Options(2, milliseconds(0)), network.Function());
  ASSERT_TRUE(batcher.ok());
  auto running = std::async(std::launch::async, [&] { return (*batcher)->Compute(Image(1)); });
  network.AwaitEntered(1);
  std::vector<std::future<absl::StatusOr<cv::Mat>>> waiting;
  for (int i = 0; i < 3; ++i) {
    waiting.push_back(std::async(std::launch::async, [&] { return (*batcher)->Compute(Image(2)); }));
  }
  while ((*batcher)->queue_depth() < 3) std::this_thread::sleep_for(milliseconds(1));
  const auto start = Clock::now();
  (*batcher)->Shutdown();
  EXPECT_LT(Clock::now() - start, milliseconds(500));  // does not wait for the running batch
  for (auto& call : waiting) {
    ASSERT_EQ(call.wait_for(std::chrono::seconds(5)), std::future_status::ready);
    EXPECT_EQ(call.get().status().code(), absl::StatusCode::kUnavailable);
  }
  EXPECT_EQ((*batcher)->Compute(Image(3)).status().code(), absl::StatusCode::kUnavailable);
  network.Release();
  EXPECT_TRUE(running.get().ok());  // the running batch finished with its result
  batcher->reset();  // joins the worker
}

TEST(DescriptorBatcherTest, DestroyingAnIdleBatcherIsQuick) {
  FakeNetwork network;
  const auto start = Clock::now();
  for (int i = 0; i < 20; ++i) {
    auto batcher = DescriptorBatcher::Create(Options(8, milliseconds(1000)), network.Function());
    ASSERT_TRUE(batcher.ok());
  }
  EXPECT_LT(Clock::now() - start, milliseconds(1000));
}

TEST(DescriptorBatcherTest, MaxBatchOneRunsEveryCallAloneOnItsOwnThread) {
  FakeNetwork network(milliseconds(5));
  auto batcher = DescriptorBatcher::Create(Options(1, milliseconds(50)), network.Function());
  ASSERT_TRUE(batcher.ok());
  const auto start = Clock::now();
  const auto results = ComputeConcurrently(**batcher, 8);
  for (int i = 0; i < 8; ++i) {
    ASSERT_TRUE(results[i].ok()) << results[i].status();
    EXPECT_FLOAT_EQ(Answer(*results[i]), 10 + i + 0.5f);
  }
  EXPECT_EQ(network.sizes(), std::vector<int>(8, 1));
  EXPECT_EQ(network.max_running(), 1);
  // No delay: 8 calls of 5 ms take well under 8 delays of 50 ms.
  EXPECT_LT(Clock::now() - start, milliseconds(300));
}

TEST(DescriptorBatcherTest, RejectsOptionsOutOfRange) {
  FakeNetwork network;
  const std::pair<DescriptorBatcherOptions, std::string> cases[] = {
      {Options(0, milliseconds(2)), "descriptor_max_batch is 0; it must be in [1, 64]"},
      {Options(65, milliseconds(2)), "descriptor_max_batch is 65"},
      {Options(8, milliseconds(-1)), "descriptor_batch_delay_ms is -1"},
      {Options(8, milliseconds(1001)), "descriptor_batch_delay_ms is 1001"},
      {Options(8, milliseconds(2), 0), "descriptor_max_queue is 0; it must be in [1, 100000]"},
  };
  for (const auto& [options, message] : cases) {
    const auto batcher = DescriptorBatcher::Create(options, network.Function());
    ASSERT_EQ(batcher.status().code(), absl::StatusCode::kInvalidArgument) << message;
    EXPECT_NE(batcher.status().message().find(message), std::string::npos) << batcher.status();
  }
}

}  // namespace
}  // namespace don::server
