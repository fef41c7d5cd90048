#pragma once
// Dynamic batching of descriptor inference on one model (issue 30): concurrent Compute calls
// on images of one size are gathered into one call of the batch function (one forward pass of
// N images), as Triton's and TF Serving's dynamic batchers do.
//
// Two modes, chosen by DescriptorBatcherOptions::max_batch:
// - max_batch 1: no batching. Each Compute runs the batch function on its own thread with
//   one image, one call at a time (a mutex): the path every call took before batching.
// - max_batch > 1: a worker thread of the batcher runs the batches. The oldest waiting image
//   fixes the batch's size (width x height); the worker waits until max_batch images of that
//   size wait or the oldest has waited max_delay, whichever comes first, then takes up to
//   max_batch images of that size in arrival order (others wait for a later batch). Under load
//   the queue already holds a full batch when a batch ends, so no delay is added.
// In both modes at most max_queue calls wait (the running batch not counted); a call beyond
// that is RESOURCE_EXHAUSTED at once rather than queued without limit.
//
// Errors: an image the model cannot take (model::CheckRgbImage) is INVALID_ARGUMENT before it
// is queued, so it never fails other callers' batch; an error of the batch function is every
// caller's of that batch. After Shutdown (or during destruction) waiting and new calls are
// UNAVAILABLE; the batch running then finishes and its callers get its results.
//
// The worker runs at the priority of the thread that created the batcher (Linux nice values
// are inherited; the model registry creates it on the gRPC thread of the call that loads the
// model). Thread-safe.

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <thread>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "opencv2/core.hpp"

namespace don::server {

struct DescriptorBatcherOptions {
  /// Images per forward pass at most, in [1, 64]; 1 runs every call on its own (no batching).
  int max_batch = 8;
  /// How long the oldest waiting image may wait for a batch to fill, in [0, 1000] ms.
  std::chrono::microseconds max_delay{2000};
  /// Calls that may wait (beyond the running batch), in [1, 100000]; more are
  /// RESOURCE_EXHAUSTED.
  int max_queue = 64;
};

/// OK, or INVALID_ARGUMENT naming the field out of range and the range (as the server's flags
/// --descriptor_max_batch, --descriptor_batch_delay_ms and --descriptor_max_queue).
absl::Status ValidateDescriptorBatcherOptions(const DescriptorBatcherOptions& options);

struct DescriptorBatcherStats {
  int64_t batches = 0;   ///< calls of the batch function
  int64_t images = 0;    ///< images in them
  int64_t rejected = 0;  ///< calls refused because the queue was full
};

class DescriptorBatcher {
 public:
  /// Describes N >= 1 images of one size (CV_8UC3, RGB): N descriptor images in the same
  /// order, as model::DescriptorModel::ComputeBatch.
  using BatchFunction =
      std::function<absl::StatusOr<std::vector<cv::Mat>>(const std::vector<cv::Mat>& rgbs)>;
  /// Called after each batch with its size (from the thread that ran it).
  using BatchObserver = std::function<void(int batch_size)>;

  /// INVALID_ARGUMENT for options out of range (ValidateDescriptorBatcherOptions).
  static absl::StatusOr<std::unique_ptr<DescriptorBatcher>> Create(
      const DescriptorBatcherOptions& options, BatchFunction describe,
      BatchObserver observer = nullptr);
  ~DescriptorBatcher();
  DescriptorBatcher(const DescriptorBatcher&) = delete;
  DescriptorBatcher& operator=(const DescriptorBatcher&) = delete;

  /// The descriptor image of `rgb` (CV_8UC3, RGB), computed in a batch with other calls'
  /// images of its size. Blocks until it is done. INVALID_ARGUMENT for an image the model
  /// refuses, RESOURCE_EXHAUSTED when max_queue calls already wait, UNAVAILABLE after
  /// Shutdown, else the batch function's result for this image.
  absl::StatusOr<cv::Mat> Compute(const cv::Mat& rgb);

  /// Answers every waiting call UNAVAILABLE and refuses new ones; returns without waiting for
  /// the batch that runs (the destructor waits for it). Idempotent.
  void Shutdown();

  /// Calls waiting now (not counting the running batch).
  int queue_depth() const;
  DescriptorBatcherStats stats() const;
  const DescriptorBatcherOptions& options() const { return options_; }

 private:
  struct Pending;
  DescriptorBatcher(const DescriptorBatcherOptions& options, BatchFunction describe,
                    BatchObserver observer);
  absl::StatusOr<cv::Mat> ComputeAlone(const cv::Mat& rgb);  // max_batch 1
  void WorkerLoop();
  /// With mutex_ held: up to max_batch waiting calls of the oldest's size, removed from
  /// queue_, once the batch is full or the oldest has waited max_delay; empty on shutdown.
  std::vector<std::shared_ptr<Pending>> NextBatch(std::unique_lock<std::mutex>& lock);
  void Run(const std::vector<std::shared_ptr<Pending>>& batch);

  const DescriptorBatcherOptions options_;
  const BatchFunction describe_;
  const BatchObserver observer_;

  mutable std::mutex mutex_;
  std::condition_variable arrived_;  // a call queued, or shutdown
  std::deque<std::shared_ptr<Pending>> queue_;  // oldest first
  int waiting_alone_ = 0;  // max_batch 1: calls waiting for run_mutex_
  bool shutdown_ = false;
  DescriptorBatcherStats stats_;
  std::mutex run_mutex_;  // max_batch 1: one batch function call at a time
  std::thread worker_;    // max_batch > 1
};

}  // namespace don::server
