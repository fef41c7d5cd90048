#pragma once
// The server's hand-eye calibration on disk: <data_dir>/calibration/hand_eye.json, a
// don.v1.HandEyeCalibration in proto3 JSON with the proto's field names ("X_EC", "rms_px"), so
// that a person can read it and any JSON parser can load it. Saving replaces the file atomically
// (server/atomic_file.h) after moving the one it replaces to hand_eye.previous.json.
//
// Thread-safe.

#include <filesystem>
#include <memory>
#include <mutex>

#include "absl/status/statusor.h"
#include "core/robot/robot.h"
#include "proto/don/v1/jobs.pb.h"

namespace don::server {

class CalibrationStore {
 public:
  /// Creates `dir` if needed.
  static absl::StatusOr<std::unique_ptr<CalibrationStore>> Create(const std::filesystem::path& dir);

  /// The stored calibration. NOT_FOUND when none was saved; DATA_LOSS naming the file when it
  /// cannot be parsed or has no valid X_EC.
  absl::StatusOr<v1::HandEyeCalibration> Load() const;
  absl::Status Save(const v1::HandEyeCalibration& calibration);

  std::filesystem::path path() const { return dir_ / "hand_eye.json"; }

 private:
  explicit CalibrationStore(std::filesystem::path dir) : dir_(std::move(dir)) {}

  std::filesystem::path dir_;
  mutable std::mutex mutex_;
};

/// At startup: applies the stored calibration's X_EC to `robot` (Robot::SetHandEyeExtrinsics).
/// OK without changing anything when none is stored; DATA_LOSS for a damaged file.
absl::Status ApplyStoredCalibration(const CalibrationStore& store, robot::Robot& robot);

}  // namespace don::server
