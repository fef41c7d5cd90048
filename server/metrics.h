#pragma once
// Prometheus metrics of the server, kept with prometheus-cpp (core) and served over HTTP at
// http://<address>/metrics in the text exposition format 0.0.4 by a small HTTP responder of its
// own (one thread, one connection at a time, GET only).
//
// What is measured, and where it comes from:
//   don_rpc_requests_total{method,code}          counter: finished RPCs, by full method name
//                                                ("/don.v1.JobService/GetJob") and gRPC code
//                                                name ("OK", "NOT_FOUND", ...)
//   don_rpc_duration_seconds{method,code}        histogram: from the call's arrival to its
//                                                status (a stream: its whole life)
//   don_jobs{type,state}                         gauge: jobs in the store by type and state,
//                                                read from the JobQueue at each scrape
//   don_training_step{job}                       gauge: last reported step of a training job
//   don_training_steps_per_second{job}           gauge
//   don_training_loss{job}                       gauge: loss of the last reported step
//   don_model_cache_resident_models              gauge  } read from the ModelRegistry at each
//   don_model_cache_resident_bytes{model}        gauge  } scrape; loads/hits/evictions are
//   don_model_cache_{loads,hits,evictions}_total counter} counters since the start
//   don_descriptor_batch_size                    histogram: images per forward pass of the
//                                                descriptor network (all models; 1 for every
//                                                call with --descriptor_max_batch=1)
//   don_descriptor_queue_depth{model}            gauge: calls waiting for each resident
//                                                model's network, read at each scrape
//   don_grasp_stage_seconds{stage}               histogram: each successful GraspPoint's time
//                                                per stage (GraspPointLatency: capture,
//                                                inference, matching, triangulation, planning,
//                                                execution, rescan, total)
// RPC metrics come from a gRPC server interceptor (MakeInterceptorFactory), so every service,
// health and reflection included, is counted the same way, with the code actually sent.
//
// Thread-safe. The sources given to SetSources must outlive the metrics (or the scrape).

#include <cstdint>
#include <memory>
#include <string>
#include <string_view>

#include "absl/status/statusor.h"
#include "grpcpp/support/server_interceptor.h"
#include "grpcpp/support/status.h"

namespace don::server {

class JobQueue;
class ModelRegistry;
}  // namespace don::server
namespace don::v1 {
class GraspPointLatency;
}  // namespace don::v1
namespace don::server {

class ServerMetrics {
 public:
  /// Starts serving /metrics on `address` (HOST:PORT or [IPv6]:PORT; port 0 picks a free port,
  /// see port()). INVALID_ARGUMENT for a malformed address or a port outside [0, 65535],
  /// UNAVAILABLE if it cannot be bound.
  static absl::StatusOr<std::unique_ptr<ServerMetrics>> Create(const std::string& address);
  ~ServerMetrics();

  /// The bound HTTP port.
  int port() const { return port_; }

  /// Where the scrape-time gauges come from; either may be null (then its metrics are absent).
  void SetSources(JobQueue* queue, ModelRegistry* registry);

  /// An interceptor factory for grpc::ServerBuilder::experimental().SetInterceptorCreators;
  /// it calls RecordRpc for each call. The metrics must outlive the server it is given to.
  std::unique_ptr<grpc::experimental::ServerInterceptorFactoryInterface>
  MakeInterceptorFactory();

  /// Counts one finished call of `method` that ended with `code` after `seconds`. At most
  /// kMaxMethods distinct method names are kept; calls of further names count as "other" (a
  /// client cannot grow the metrics without bound by inventing method names).
  void RecordRpc(std::string_view method, grpc::StatusCode code, double seconds);
  static constexpr int kMaxMethods = 256;

  /// The latest progress of training job `job` ("jobs/<id>").
  void RecordTrainingProgress(const std::string& job, int step, double steps_per_second,
                              double loss);

  /// One forward pass of the descriptor network over `batch_size` images.
  void RecordDescriptorBatch(int batch_size);

  /// The stage times of one GraspPoint.
  void RecordGraspLatency(const v1::GraspPointLatency& latency);

 private:
  struct Impl;
  ServerMetrics() = default;
  std::unique_ptr<Impl> impl_;
  int port_ = 0;
};

}  // namespace don::server
