#include "server/reference_store.h"

#include <algorithm>
#include <fstream>
#include <iterator>

#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"
#include "server/atomic_file.h"
#include "server/job_queue.h"
#include "server/log.h"
#include "server/resource_names.h"

namespace don::server {
namespace fs = std::filesystem;
namespace {

constexpr char kSuffix[] = ".pb";

int64_t SequenceOf(const v1::Reference& reference) {
  return reference.create_time().seconds() * 1'000'000'000 + reference.create_time().nanos();
}

}  // namespace

absl::StatusOr<std::unique_ptr<ReferenceStore>> ReferenceStore::Create(const fs::path& dir) {
  std::error_code error;
  fs::create_directories(dir, error);
  if (error) {
    return absl::PermissionDeniedError(
        absl::StrCat("cannot create ", dir.string(), ": ", error.message()));
  }
  std::unique_ptr<ReferenceStore> store(new ReferenceStore(dir));
  for (const auto& entry : fs::directory_iterator(dir, error)) {
    const fs::path path = entry.path();
    const std::string filename = path.filename().string();
    if (filename.size() > 4 && filename.substr(filename.size() - 4) == ".tmp") {
      fs::remove(path, error);  // a write that never finished
      continue;
    }
    if (path.extension() != kSuffix) continue;
    const std::string id = path.stem().string();
    std::ifstream in(path, std::ios::binary);
    const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    v1::Reference reference;
    if (!ValidateId(id, "reference id").ok() || !reference.ParseFromString(bytes) ||
        reference.name() != MakeName("references", id)) {
      LogEvent("reference_unreadable", {{"path", path.string()}}, LogLevel::kWarning);
      continue;
    }
    int64_t sequence = SequenceOf(reference);
    while (store->by_sequence_.count(sequence)) ++sequence;  // equal timestamps stay distinct
    store->by_sequence_[sequence] = id;
    store->last_sequence_ = std::max(store->last_sequence_, sequence);
    if (!reference.request_id().empty()) store->by_request_id_[reference.request_id()] = id;
    store->by_id_[id] = std::move(reference);
  }
  if (error) {
    return absl::InternalError(absl::StrCat("cannot list ", dir.string(), ": ", error.message()));
  }
  return store;
}

bool ReferenceStore::SameRequest(const v1::Reference& a, const v1::Reference& b) {
  return a.model() == b.model() && a.frame() == b.frame() && a.u() == b.u() && a.v() == b.v() &&
         a.image_width() == b.image_width() && a.image_height() == b.image_height() &&
         a.display_name() == b.display_name() && a.max_views() == b.max_views();
}

absl::StatusOr<v1::Reference> ReferenceStore::Add(v1::Reference reference) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (!reference.request_id().empty()) {
    auto it = by_request_id_.find(reference.request_id());
    if (it != by_request_id_.end()) {
      const v1::Reference& earlier = by_id_.at(it->second);
      if (SameRequest(earlier, reference)) return earlier;
      return absl::AlreadyExistsError(absl::StrCat(
          "request_id \"", reference.request_id(), "\" was already used for ", earlier.name(),
          " with other parameters; use a new request_id for a new reference"));
    }
  }
  const std::string id = NewId();
  const int64_t sequence = std::max(NowNs(), last_sequence_ + 1);
  reference.set_name(MakeName("references", id));
  reference.mutable_create_time()->set_seconds(sequence / 1'000'000'000);
  reference.mutable_create_time()->set_nanos(static_cast<int32_t>(sequence % 1'000'000'000));
  std::string bytes;
  if (!reference.SerializeToString(&bytes)) {
    return absl::InternalError("cannot serialise the reference");
  }
  DON_RETURN_IF_ERROR(WriteFileAtomically(PathOf(id), bytes));
  last_sequence_ = sequence;
  by_sequence_[sequence] = id;
  if (!reference.request_id().empty()) by_request_id_[reference.request_id()] = id;
  by_id_[id] = reference;
  return reference;
}

std::optional<v1::Reference> ReferenceStore::FindByRequestId(const std::string& request_id) const {
  if (request_id.empty()) return std::nullopt;
  std::lock_guard<std::mutex> lock(mutex_);
  auto it = by_request_id_.find(request_id);
  if (it == by_request_id_.end()) return std::nullopt;
  return by_id_.at(it->second);
}

absl::StatusOr<v1::Reference> ReferenceStore::Get(const std::string& id) const {
  std::lock_guard<std::mutex> lock(mutex_);
  auto it = by_id_.find(id);
  if (it == by_id_.end()) {
    return absl::NotFoundError(absl::StrCat("reference references/", id, " not found"));
  }
  return it->second;
}

std::vector<std::pair<int64_t, v1::Reference>> ReferenceStore::List(
    int64_t before_sequence, int limit, const std::string& model) const {
  std::lock_guard<std::mutex> lock(mutex_);
  std::vector<std::pair<int64_t, v1::Reference>> page;
  auto it = before_sequence == 0 ? by_sequence_.end() : by_sequence_.lower_bound(before_sequence);
  while (it != by_sequence_.begin() && static_cast<int>(page.size()) < limit) {
    --it;
    const v1::Reference& reference = by_id_.at(it->second);
    if (!model.empty() && reference.model() != model) continue;
    page.emplace_back(it->first, reference);
  }
  return page;
}

absl::Status ReferenceStore::Delete(const std::string& id) {
  std::lock_guard<std::mutex> lock(mutex_);
  auto it = by_id_.find(id);
  if (it == by_id_.end()) {
    return absl::NotFoundError(absl::StrCat("reference references/", id, " not found"));
  }
  std::error_code error;
  fs::remove(PathOf(id), error);
  if (error) {
    return absl::InternalError(
        absl::StrCat("cannot remove ", PathOf(id).string(), ": ", error.message()));
  }
  for (auto s = by_sequence_.begin(); s != by_sequence_.end(); ++s) {
    if (s->second == id) {
      by_sequence_.erase(s);
      break;
    }
  }
  if (!it->second.request_id().empty()) by_request_id_.erase(it->second.request_id());
  by_id_.erase(it);
  return absl::OkStatus();
}

}  // namespace don::server
