#include "server/calibration_store.h"

#include <fstream>
#include <iterator>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/common/status_macros.h"
#include "google/protobuf/util/json_util.h"
#include "server/atomic_file.h"
#include "server/log.h"
#include "server/proto_convert.h"

namespace don::server {
namespace fs = std::filesystem;

absl::StatusOr<std::unique_ptr<CalibrationStore>> CalibrationStore::Create(const fs::path& dir) {
  std::error_code error;
  fs::create_directories(dir, error);
  if (error) {
    return absl::PermissionDeniedError(
        absl::StrCat("cannot create ", dir.string(), ": ", error.message()));
  }
  return std::unique_ptr<CalibrationStore>(new CalibrationStore(dir));
}

absl::StatusOr<v1::HandEyeCalibration> CalibrationStore::Load() const {
  std::lock_guard<std::mutex> lock(mutex_);
  const fs::path file = path();
  std::error_code error;
  if (!fs::exists(file, error)) {
    return absl::NotFoundError(
        "no hand-eye calibration is stored yet; run one with CalibrationService.Calibrate "
        "(donctl robot calibrate)");
  }
  std::ifstream in(file, std::ios::binary);
  const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  v1::HandEyeCalibration calibration;
  const auto parsed = google::protobuf::util::JsonStringToMessage(text, &calibration);
  if (!in || !parsed.ok()) {
    return absl::DataLossError(absl::StrCat("the calibration file ", file.string(),
                                            " cannot be read: ", parsed.ToString(),
                                            "; move it away to start uncalibrated"));
  }
  if (absl::Status valid =
          PoseFromProto(calibration.has_x_ec() ? &calibration.x_ec() : nullptr, "X_EC").status();
      !valid.ok()) {
    return absl::DataLossError(
        absl::StrCat("the calibration file ", file.string(), " is damaged: ", valid.message()));
  }
  return calibration;
}

absl::Status CalibrationStore::Save(const v1::HandEyeCalibration& calibration) {
  google::protobuf::util::JsonPrintOptions options;
  options.add_whitespace = true;
  options.preserve_proto_field_names = true;
  options.always_print_primitive_fields = true;
  std::string text;
  if (!google::protobuf::util::MessageToJsonString(calibration, &text, options).ok()) {
    return absl::InternalError("cannot serialise the calibration");
  }
  std::lock_guard<std::mutex> lock(mutex_);
  const fs::path file = path();
  std::error_code error;
  if (fs::exists(file, error)) {
    fs::copy_file(file, dir_ / "hand_eye.previous.json", fs::copy_options::overwrite_existing,
                  error);
    if (error) {
      return absl::InternalError(
          absl::StrCat("cannot keep the previous calibration: ", error.message()));
    }
  }
  return WriteFileAtomically(file, text);
}

absl::Status ApplyStoredCalibration(const CalibrationStore& store, robot::Robot& robot) {
  absl::StatusOr<v1::HandEyeCalibration> calibration = store.Load();
  if (absl::IsNotFound(calibration.status())) return absl::OkStatus();
  DON_RETURN_IF_ERROR(calibration.status());
  DON_ASSIGN_OR_RETURN(const geometry::RigidTransform X_EC,
                       PoseFromProto(&calibration->x_ec(), "X_EC"));
  if (absl::Status applied = robot.SetHandEyeExtrinsics(X_EC); !applied.ok()) {
    return absl::DataLossError(absl::StrCat("the calibration in ", store.path().string(),
                                            " cannot be applied: ", applied.message()));
  }
  LogEvent("calibration_applied", {{"file", store.path().string()},
                                   {"job", calibration->job()},
                                   {"rms_px", absl::StrFormat("%.3f", calibration->rms_px())}});
  return absl::OkStatus();
}

}  // namespace don::server
