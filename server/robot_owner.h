#pragma once
// Exclusive ownership of the one robot the server drives.
//
// Motion, capture, gripper and reset calls need a Lease. Interactive RPCs take one with
// TryAcquire (ABORTED while a job or another call holds the robot: the client retries later);
// jobs wait for one with Acquire. EStop needs no lease and never waits: it goes straight to
// Robot::EStop, which latches, so a running job's next robot call fails.
//
// Thread-safe. The robot must outlive the owner.

#include <condition_variable>
#include <functional>
#include <mutex>
#include <string>

#include "absl/status/statusor.h"
#include "core/robot/robot.h"

namespace don::server {

class RobotOwner {
 public:
  /// While held, the robot is the holder's; released on destruction.
  class Lease {
   public:
    Lease(Lease&& other) noexcept : owner_(other.owner_) { other.owner_ = nullptr; }
    Lease& operator=(Lease&&) = delete;
    ~Lease();
    robot::Robot& robot() const { return *owner_->robot_; }

   private:
    friend class RobotOwner;
    explicit Lease(RobotOwner* owner) : owner_(owner) {}
    RobotOwner* owner_;
  };

  explicit RobotOwner(robot::Robot* robot) : robot_(robot) {}

  /// A lease now, or ABORTED naming the current holder.
  absl::StatusOr<Lease> TryAcquire(const std::string& holder);
  /// Waits for a lease; CANCELLED once `give_up()` returns true (polled every 50 ms).
  absl::StatusOr<Lease> Acquire(const std::string& holder, const std::function<bool()>& give_up);
  /// Latches the robot's e-stop at once, whoever holds it.
  void EStop() { robot_->EStop(); }

  /// Who holds the robot ("" when free), e.g. "jobs/0123abcd" or "interactive".
  std::string holder() const;
  /// For thread-safe reads (Status(), camera()) that need no lease.
  const robot::Robot& robot() const { return *robot_; }

 private:
  void Release();

  robot::Robot* robot_;
  mutable std::mutex mutex_;
  std::condition_variable released_;
  std::string holder_;
};

}  // namespace don::server
