#pragma once
// don.v1.CalibrationService: Calibrate submits a CalibrateHandEye job (robot lane,
// CalibrationRunner); GetCalibration reads the CalibrationStore.

#include "proto/don/v1/calibration.grpc.pb.h"
#include "server/calibration_store.h"
#include "server/job_queue.h"

namespace don::server {

class CalibrationServiceImpl final : public v1::CalibrationService::Service {
 public:
  /// Pointers must outlive the service.
  CalibrationServiceImpl(JobQueue* queue, const CalibrationStore* store)
      : queue_(queue), store_(store) {}

  grpc::Status Calibrate(grpc::ServerContext*, const v1::CalibrateRequest* request,
                         v1::Job* response) override;
  grpc::Status GetCalibration(grpc::ServerContext*, const v1::GetCalibrationRequest*,
                              v1::HandEyeCalibration* response) override;

 private:
  JobQueue* queue_;
  const CalibrationStore* store_;
};

}  // namespace don::server
