#pragma once
// Trained models held in memory for the interactive calls (descriptors, matches), loaded on
// demand and cached under a memory budget.
//
// Get(id) returns the loaded model, loading it on first use through model::DescriptorModel::Load
// from the path the locator gives (the locator decides what may be served: the server's only
// resolves models whose training job SUCCEEDED, so a model being written is never loaded).
// A model's memory is estimated as the size of its weight file. When the resident models exceed
// the budget, the least recently used ones are dropped from the cache (calls still holding one
// keep it alive until they finish); the model just used always stays, even if alone it exceeds
// the budget.
//
// Inference: each loaded model has a DescriptorBatcher (server/descriptor_batcher.h), which
// gathers concurrent Compute calls on images of one size into one forward pass
// (ModelRegistryOptions::batching; max_batch 1 runs the calls one at a time on their own
// threads) and bounds the calls that wait (RESOURCE_EXHAUSTED past it). DescriptorModel is not
// safe for concurrent Compute calls; the batcher runs one forward pass at a time per model.
//
// Thread-safe. The registry's own lock is held only for map updates, never while loading or
// computing, so a slow load of one model does not block calls on another.

#include <atomic>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <list>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "absl/status/statusor.h"
#include "core/model/descriptor_model.h"
#include "server/descriptor_batcher.h"
#include "opencv2/core.hpp"

namespace don::server {

/// One model of the registry.
class LoadedModel {
 public:
  /// The descriptor image of `rgb` (CV_8UC3, RGB): CV_32FC(D), same size, computed in a batch
  /// with concurrent calls' images of its size. Thread-safe. DescriptorBatcher::Compute's
  /// errors (RESOURCE_EXHAUSTED when the model's queue is full).
  absl::StatusOr<cv::Mat> Compute(const cv::Mat& rgb) const;
  const model::ModelConfig& config() const { return model_->config(); }
  int64_t bytes() const { return bytes_.load(); }
  /// Calls waiting for the model's network now (DescriptorBatcher::queue_depth).
  int queue_depth() const { return batcher_ ? batcher_->queue_depth() : 0; }

 private:
  friend class ModelRegistry;
  mutable std::mutex mutex_;  // guards loading (model_, batcher_, load_status_, attempted_)
  std::unique_ptr<model::DescriptorModel> model_;
  std::unique_ptr<DescriptorBatcher> batcher_;  // after model_: stops before the model goes
  absl::Status load_status_ = absl::UnknownError("not loaded yet");
  bool attempted_ = false;
  std::atomic<int64_t> bytes_{0};  // read by the registry without mutex_
};

struct ModelRegistryOptions {
  int64_t budget_bytes = int64_t{2} << 30;
  int num_threads = 2;  ///< for DescriptorModel::Load (LibTorch's thread count is process-wide)
  std::string device = "cpu";  ///< for DescriptorModel::Load (model::ModelConfig::device)
  /// Each model's batching (valid: ValidateDescriptorBatcherOptions).
  DescriptorBatcherOptions batching;
  /// Called after every forward pass of any model with its batch size (metrics); may be empty.
  DescriptorBatcher::BatchObserver on_batch;
};

struct ModelRegistryStats {
  int64_t loads = 0;      ///< successful loads from disk
  int64_t hits = 0;       ///< calls served by a model already in memory
  int64_t evictions = 0;  ///< models dropped for the budget
  int64_t resident_bytes = 0;
  int resident_models = 0;
};

class ModelRegistry {
 public:
  /// Maps a model id to its weight file (model.pt), or an error for the caller (NOT_FOUND,
  /// FAILED_PRECONDITION for a model not ready).
  using Locator = std::function<absl::StatusOr<std::filesystem::path>(const std::string& id)>;

  ModelRegistry(const ModelRegistryOptions& options, Locator locator)
      : options_(options), locator_(std::move(locator)) {}

  /// The model, loaded if needed. The locator's error, or the load's (e.g. DATA_LOSS for a
  /// corrupt file).
  absl::StatusOr<std::shared_ptr<const LoadedModel>> Get(const std::string& id);
  /// Drops the model from the cache (after DeleteModel).
  void Evict(const std::string& id);
  /// For a server that stops: every call waiting for a resident model's network is answered
  /// UNAVAILABLE (DescriptorBatcher::Shutdown; a batch that runs finishes), and Get answers
  /// UNAVAILABLE from now on, so no call is left waiting on inference. Idempotent.
  void Shutdown();

  /// Whether the model is in memory now.
  bool IsResident(const std::string& id) const;
  /// The error of the model's last failed load, if its last load failed (cleared by a
  /// successful load or Evict).
  std::optional<absl::Status> LoadFailure(const std::string& id) const;

  ModelRegistryStats stats() const;
  /// The ids of the models in memory and the estimated bytes of each.
  std::vector<std::pair<std::string, int64_t>> ResidentModels() const;
  /// The ids of the models in memory and the calls waiting for each (LoadedModel::queue_depth).
  std::vector<std::pair<std::string, int>> QueueDepths() const;

 private:
  void EvictForBudget(const std::string& keep);  // with mutex_ held

  ModelRegistryOptions options_;
  Locator locator_;
  mutable std::mutex mutex_;
  std::map<std::string, std::shared_ptr<LoadedModel>> models_;
  std::list<std::string> recency_;  // most recently used first
  std::map<std::string, absl::Status> load_failures_;
  ModelRegistryStats stats_;
  std::atomic<bool> shut_down_{false};
};

}  // namespace don::server
