#include "server/descriptor_batcher.h"

#include <algorithm>
#include <exception>
#include <future>
#include <utility>

#include "absl/strings/str_cat.h"
#include "core/common/openmp_pool.h"
#include "core/model/descriptor_model.h"

namespace don::server {

using Clock = std::chrono::steady_clock;

struct DescriptorBatcher::Pending {
  cv::Mat rgb;
  Clock::time_point arrival;
  std::promise<absl::StatusOr<cv::Mat>> result;
};

absl::Status ValidateDescriptorBatcherOptions(const DescriptorBatcherOptions& options) {
  if (options.max_batch < 1 || options.max_batch > 64) {
    return absl::InvalidArgumentError(
        absl::StrCat("descriptor_max_batch is ", options.max_batch, "; it must be in [1, 64]"));
  }
  if (options.max_delay.count() < 0 || options.max_delay > std::chrono::seconds(1)) {
    return absl::InvalidArgumentError(absl::StrCat("descriptor_batch_delay_ms is ",
                                                   options.max_delay.count() / 1000.0,
                                                   "; it must be in [0, 1000]"));
  }
  if (options.max_queue < 1 || options.max_queue > 100000) {
    return absl::InvalidArgumentError(absl::StrCat(
        "descriptor_max_queue is ", options.max_queue, "; it must be in [1, 100000]"));
  }
  return absl::OkStatus();
}

absl::StatusOr<std::unique_ptr<DescriptorBatcher>> DescriptorBatcher::Create(
    const DescriptorBatcherOptions& options, BatchFunction describe, BatchObserver observer) {
  if (absl::Status valid = ValidateDescriptorBatcherOptions(options); !valid.ok()) return valid;
  if (!describe) return absl::InvalidArgumentError("the batch function is empty");
  return std::unique_ptr<DescriptorBatcher>(
      new DescriptorBatcher(options, std::move(describe), std::move(observer)));
}

DescriptorBatcher::DescriptorBatcher(const DescriptorBatcherOptions& options,
                                     BatchFunction describe, BatchObserver observer)
    : options_(options), describe_(std::move(describe)), observer_(std::move(observer)) {
  if (options_.max_batch > 1) worker_ = std::thread([this] { WorkerLoop(); });
}

DescriptorBatcher::~DescriptorBatcher() {
  Shutdown();
  if (worker_.joinable()) worker_.join();
}

void DescriptorBatcher::Shutdown() {
  std::deque<std::shared_ptr<Pending>> refused;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    shutdown_ = true;
    refused.swap(queue_);
  }
  arrived_.notify_all();
  for (const auto& pending : refused) {
    pending->result.set_value(
        absl::UnavailableError("the model is shutting down (the server is stopping)"));
  }
}

int DescriptorBatcher::queue_depth() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return static_cast<int>(queue_.size()) + waiting_alone_;
}

DescriptorBatcherStats DescriptorBatcher::stats() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return stats_;
}

namespace {

absl::Status QueueFull(int max_queue) {
  return absl::ResourceExhaustedError(absl::StrCat(
      "the model's inference queue is full (", max_queue,
      " calls wait; the server's --descriptor_max_queue); retry later or with fewer concurrent "
      "calls"));
}

/// `describe(images)`, with any exception it throws as INTERNAL (the worker must survive it).
absl::StatusOr<std::vector<cv::Mat>> CallDescribe(const DescriptorBatcher::BatchFunction& describe,
                                                  const std::vector<cv::Mat>& images) {
  try {
    // The OpenMP pool of the forward pass ends with it, so that an idle batcher does not slow a
    // training job's parallel regions (core/common/openmp_pool.h).
    absl::StatusOr<std::vector<cv::Mat>> described = absl::InternalError("not run");
    common::RunReleasingOpenMpPool([&] { described = describe(images); });
    if (described.ok() && described->size() != images.size()) {
      return absl::InternalError(absl::StrCat("the batch function returned ", described->size(),
                                              " descriptor images for ", images.size(),
                                              " images"));
    }
    return described;
  } catch (const std::exception& e) {
    return absl::InternalError(absl::StrCat("descriptor inference on ", images.size(),
                                            " images threw: ", e.what()));
  }
}

}  // namespace

absl::StatusOr<cv::Mat> DescriptorBatcher::Compute(const cv::Mat& rgb) {
  if (absl::Status valid = model::CheckRgbImage(rgb); !valid.ok()) return valid;
  if (options_.max_batch == 1) return ComputeAlone(rgb);
  auto pending = std::make_shared<Pending>();
  pending->rgb = rgb;
  pending->arrival = Clock::now();
  std::future<absl::StatusOr<cv::Mat>> result = pending->result.get_future();
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (shutdown_) return absl::UnavailableError("the model is shutting down");
    if (static_cast<int>(queue_.size()) >= options_.max_queue) {
      ++stats_.rejected;
      return QueueFull(options_.max_queue);
    }
    queue_.push_back(std::move(pending));
  }
  arrived_.notify_one();
  return result.get();
}

absl::StatusOr<cv::Mat> DescriptorBatcher::ComputeAlone(const cv::Mat& rgb) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (shutdown_) return absl::UnavailableError("the model is shutting down");
    if (waiting_alone_ >= options_.max_queue) {
      ++stats_.rejected;
      return QueueFull(options_.max_queue);
    }
    ++waiting_alone_;
  }
  std::lock_guard<std::mutex> run(run_mutex_);
  {
    std::lock_guard<std::mutex> lock(mutex_);
    --waiting_alone_;
    if (shutdown_) return absl::UnavailableError("the model is shutting down");
    ++stats_.batches;
    ++stats_.images;
  }
  absl::StatusOr<std::vector<cv::Mat>> described = CallDescribe(describe_, {rgb});
  if (observer_) observer_(1);
  if (!described.ok()) return described.status();
  return std::move(described->front());
}

std::vector<std::shared_ptr<DescriptorBatcher::Pending>> DescriptorBatcher::NextBatch(
    std::unique_lock<std::mutex>& lock) {
  arrived_.wait(lock, [this] { return shutdown_ || !queue_.empty(); });
  if (shutdown_) return {};
  const cv::Size size = queue_.front()->rgb.size();
  const auto of_size = [&] {
    return std::count_if(queue_.begin(), queue_.end(),
                         [&](const auto& pending) { return pending->rgb.size() == size; });
  };
  arrived_.wait_until(lock, queue_.front()->arrival + options_.max_delay,
                      [&] { return shutdown_ || of_size() >= options_.max_batch; });
  if (shutdown_) return {};
  std::vector<std::shared_ptr<Pending>> batch;
  for (auto it = queue_.begin();
       it != queue_.end() && static_cast<int>(batch.size()) < options_.max_batch;) {
    if ((*it)->rgb.size() == size) {
      batch.push_back(std::move(*it));
      it = queue_.erase(it);
    } else {
      ++it;
    }
  }
  ++stats_.batches;
  stats_.images += static_cast<int64_t>(batch.size());
  return batch;
}

void DescriptorBatcher::Run(const std::vector<std::shared_ptr<Pending>>& batch) {
  std::vector<cv::Mat> images;
  images.reserve(batch.size());
  for (const auto& pending : batch) images.push_back(pending->rgb);
  absl::StatusOr<std::vector<cv::Mat>> described = CallDescribe(describe_, images);
  if (observer_) observer_(static_cast<int>(batch.size()));
  for (size_t i = 0; i < batch.size(); ++i) {
    if (described.ok()) {
      batch[i]->result.set_value(std::move((*described)[i]));
    } else {
      batch[i]->result.set_value(described.status());
    }
  }
}

void DescriptorBatcher::WorkerLoop() {
  while (true) {
    std::vector<std::shared_ptr<Pending>> batch;
    {
      std::unique_lock<std::mutex> lock(mutex_);
      batch = NextBatch(lock);
    }
    if (batch.empty()) return;  // shut down (NextBatch returns a batch of >= 1 otherwise)
    Run(batch);
  }
}

}  // namespace don::server
