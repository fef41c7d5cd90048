#include "server/calibration_service.h"

#include "google/protobuf/util/json_util.h"
#include "server/calibration_runner.h"
#include "server/job_service.h"
#include "server/status_mapping.h"

namespace don::server {

grpc::Status CalibrationServiceImpl::Calibrate(grpc::ServerContext*,
                                               const v1::CalibrateRequest* request,
                                               v1::Job* response) {
  absl::Status valid = ValidateCalibrateRequest(*request);
  if (!valid.ok()) return ToGrpcStatus(valid);
  // The params identify the request for idempotency: everything but the request_id.
  v1::CalibrateRequest params = *request;
  params.clear_request_id();
  std::string params_json;
  if (!google::protobuf::util::MessageToJsonString(params, &params_json).ok()) {
    return ToGrpcStatus(absl::InternalError("cannot serialise the request"));
  }
  absl::StatusOr<JobRecord> job =
      queue_->Submit(kCalibrateHandEyeJobType, request->request_id(), params_json);
  if (!job.ok()) return ToGrpcStatus(job.status());
  *response = JobToProto(*job);
  return grpc::Status::OK;
}

grpc::Status CalibrationServiceImpl::GetCalibration(grpc::ServerContext*,
                                                    const v1::GetCalibrationRequest*,
                                                    v1::HandEyeCalibration* response) {
  absl::StatusOr<v1::HandEyeCalibration> calibration = store_->Load();
  if (!calibration.ok()) return ToGrpcStatus(calibration.status());
  *response = *std::move(calibration);
  return grpc::Status::OK;
}

}  // namespace don::server
