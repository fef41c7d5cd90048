#include "server/robot_owner.h"

#include <chrono>

#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"

namespace don::server {

RobotOwner::Lease::~Lease() {
  if (owner_) owner_->Release();
}

absl::StatusOr<RobotOwner::Lease> RobotOwner::TryAcquire(const std::string& holder) {
  DON_CHECK(!holder.empty());
  std::lock_guard<std::mutex> lock(mutex_);
  if (!holder_.empty()) {
    return absl::AbortedError(
        absl::StrCat("robot is busy (held by ", holder_, "); retry when it is free"));
  }
  holder_ = holder;
  return Lease(this);
}

absl::StatusOr<RobotOwner::Lease> RobotOwner::Acquire(const std::string& holder,
                                                      const std::function<bool()>& give_up) {
  DON_CHECK(!holder.empty());
  std::unique_lock<std::mutex> lock(mutex_);
  while (!holder_.empty()) {
    if (give_up && give_up()) {
      return absl::CancelledError(absl::StrCat(holder, " stopped waiting for the robot"));
    }
    released_.wait_for(lock, std::chrono::milliseconds(50));
  }
  holder_ = holder;
  return Lease(this);
}

std::string RobotOwner::holder() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return holder_;
}

void RobotOwner::Release() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    holder_.clear();
  }
  released_.notify_all();
}

}  // namespace don::server
