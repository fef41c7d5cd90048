#include "server/model_registry.h"

#include <algorithm>

#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"
#include "server/log.h"

namespace don::server {
namespace fs = std::filesystem;

absl::StatusOr<cv::Mat> LoadedModel::Compute(const cv::Mat& rgb) const {
  // batcher_ is set once, before the registry hands the model out.
  return batcher_->Compute(rgb);
}

absl::StatusOr<std::shared_ptr<const LoadedModel>> ModelRegistry::Get(const std::string& id) {
  if (shut_down_.load()) {
    return absl::UnavailableError(absl::StrCat("models/", id, ": the server is shutting down"));
  }
  std::shared_ptr<LoadedModel> entry;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    auto found = models_.find(id);
    if (found != models_.end()) {
      entry = found->second;
      recency_.remove(id);
      recency_.push_front(id);
    }
  }
  if (entry) {
    std::lock_guard<std::mutex> lock(entry->mutex_);
    if (entry->attempted_ && entry->load_status_.ok()) {
      std::lock_guard<std::mutex> registry_lock(mutex_);
      ++stats_.hits;
      return std::shared_ptr<const LoadedModel>(entry);
    }
  }
  // Not resident (or a concurrent first load failed): locate and load. Several callers may race
  // here for one model; the first to insert wins and the others wait on its entry's mutex.
  absl::StatusOr<fs::path> path = locator_(id);
  if (!path.ok()) return path.status();
  {
    std::lock_guard<std::mutex> lock(mutex_);
    auto& slot = models_[id];
    if (!slot) slot = std::make_shared<LoadedModel>();
    entry = slot;
    recency_.remove(id);
    recency_.push_front(id);
  }
  std::unique_lock<std::mutex> entry_lock(entry->mutex_);
  if (!entry->attempted_ || !entry->load_status_.ok()) {
    entry->attempted_ = true;
    auto loaded = model::DescriptorModel::Load(path->string(), options_.num_threads,
                                               options_.device);
    if (!loaded.ok()) {
      entry->load_status_ = loaded.status();
      entry_lock.unlock();
      std::lock_guard<std::mutex> lock(mutex_);
      load_failures_[id] = loaded.status();
      auto found = models_.find(id);
      if (found != models_.end() && found->second == entry) {
        models_.erase(found);
        recency_.remove(id);
      }
      return absl::Status(loaded.status().code(),
                          absl::StrCat("models/", id, ": ", loaded.status().message()));
    }
    const model::DescriptorModel* network = loaded->get();
    absl::StatusOr<std::unique_ptr<DescriptorBatcher>> batcher = DescriptorBatcher::Create(
        options_.batching,
        [network](const std::vector<cv::Mat>& rgbs) { return network->ComputeBatch(rgbs); },
        options_.on_batch);
    DON_CHECK(batcher.ok());  // options are validated before the registry is built
    // A load that ends after Shutdown gives a batcher that refuses calls like the others.
    if (shut_down_.load()) (*batcher)->Shutdown();
    entry->model_ = std::move(*loaded);
    entry->batcher_ = std::move(*batcher);
    entry->load_status_ = absl::OkStatus();
    std::error_code error;
    const auto bytes = fs::file_size(*path, error);
    entry->bytes_.store(error ? 0 : static_cast<int64_t>(bytes));
    entry_lock.unlock();
    std::lock_guard<std::mutex> lock(mutex_);
    load_failures_.erase(id);
    ++stats_.loads;
    LogEvent("model_loaded",
             {{"model", absl::StrCat("models/", id)}, {"bytes", absl::StrCat(entry->bytes())}});
    EvictForBudget(id);
  } else {
    entry_lock.unlock();
    std::lock_guard<std::mutex> lock(mutex_);
    ++stats_.hits;
  }
  return std::shared_ptr<const LoadedModel>(entry);
}

void ModelRegistry::EvictForBudget(const std::string& keep) {
  auto resident = [&] {
    int64_t bytes = 0;
    for (const auto& [id, model] : models_) bytes += model->bytes();
    return bytes;
  };
  while (resident() > options_.budget_bytes && recency_.size() > 1) {
    const std::string victim = recency_.back();
    if (victim == keep) break;
    recency_.pop_back();
    models_.erase(victim);
    ++stats_.evictions;
    LogEvent("model_evicted", {{"model", absl::StrCat("models/", victim)}});
  }
}

void ModelRegistry::Evict(const std::string& id) {
  std::lock_guard<std::mutex> lock(mutex_);
  models_.erase(id);
  recency_.remove(id);
  load_failures_.erase(id);
}

void ModelRegistry::Shutdown() {
  shut_down_.store(true);
  std::vector<std::shared_ptr<LoadedModel>> entries;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    for (const auto& [id, entry] : models_) entries.push_back(entry);
  }
  // One entry's lock at a time, never with the registry's (Get takes the two in that order).
  for (const std::shared_ptr<LoadedModel>& entry : entries) {
    std::lock_guard<std::mutex> lock(entry->mutex_);
    if (entry->batcher_) entry->batcher_->Shutdown();
  }
}

bool ModelRegistry::IsResident(const std::string& id) const {
  std::lock_guard<std::mutex> lock(mutex_);
  auto found = models_.find(id);
  return found != models_.end() && found->second->bytes() > 0;
}

std::optional<absl::Status> ModelRegistry::LoadFailure(const std::string& id) const {
  std::lock_guard<std::mutex> lock(mutex_);
  auto found = load_failures_.find(id);
  if (found == load_failures_.end()) return std::nullopt;
  return found->second;
}

ModelRegistryStats ModelRegistry::stats() const {
  std::lock_guard<std::mutex> lock(mutex_);
  ModelRegistryStats stats = stats_;
  stats.resident_models = static_cast<int>(models_.size());
  stats.resident_bytes = 0;
  for (const auto& [id, model] : models_) stats.resident_bytes += model->bytes();
  return stats;
}

std::vector<std::pair<std::string, int64_t>> ModelRegistry::ResidentModels() const {
  std::lock_guard<std::mutex> lock(mutex_);
  std::vector<std::pair<std::string, int64_t>> resident;
  for (const auto& [id, model] : models_) resident.emplace_back(id, model->bytes());
  return resident;
}

std::vector<std::pair<std::string, int>> ModelRegistry::QueueDepths() const {
  std::lock_guard<std::mutex> lock(mutex_);
  std::vector<std::pair<std::string, int>> depths;
  for (const auto& [id, model] : models_) {
    if (model->bytes() > 0) depths.emplace_back(id, model->queue_depth());
  }
  return depths;
}

}  // namespace don::server
