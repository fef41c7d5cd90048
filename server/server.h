#pragma once
// The Dense Object Nets gRPC server: owns the data directory, the robot, the job queue and the
// services, and serves them (plus the standard health service and server reflection).
//
// Data directory layout:
//   <data_dir>/don.db          SQLite (WAL): jobs, scenes and models tables
//   <data_dir>/scenes/<id>/    one scene log per scene (DON layout)
//   <data_dir>/models/<id>/    one trained model per training job (model.pt, config.yaml,
//                              training_log.csv, descriptor_stats.yaml); .training-<id>/ while
//                              its job runs (with checkpoints, kept across restarts)
//   <data_dir>/references/<id>.pb  one grasp reference each (GraspingService.SetReference)
//   <data_dir>/calibration/hand_eye.json  the hand-eye calibration in use (applied at start)
//   <data_dir>/LOCK            held (flock) while a server uses the directory: exclusively with
//                              the SQLite job store, shared with a PostgreSQL one (then several
//                              servers on one host may share the directory, docs/scale.md)
//
// Job store: SQLite in don.db (the default: one server), or a PostgreSQL database that several
// servers share as one queue (`job_store` = postgresql://..., server/postgres_job_store.h).
//
// Message limits: requests and responses up to `max_message_bytes` (default 64 MiB; gRPC's own
// default of 4 MiB is too small for a 640x480 descriptor image with D >= 4 floats: 1.2 MB per
// descriptor dimension). The limits are documented for clients in proto/don/v1/common.proto.
//
// Job lanes: "robot" (one worker: the robot is exclusive), "training" (`training_jobs`
// workers: training jobs and the ranks of other servers' data-parallel training jobs) and
// "processing" (one worker: scene fusion, no robot). Interactive calls run on gRPC's threads and
// share no lock with any lane.
//
// Thread-safe: Shutdown may be called from any thread, once or more.

#include <atomic>
#include <chrono>
#include <filesystem>
#include <memory>
#include <string>

#include "absl/status/statusor.h"
#include "grpcpp/server.h"
#include "server/auth.h"
#include "server/descriptor_batcher.h"
#include "server/stream_limiter.h"

namespace don::robot {
class SimRobot;
}

namespace don::server {

struct ServerOptions {
  /// host:port to listen on; port 0 picks a free port (see DonServer::port()).
  std::string address = "127.0.0.1:50051";
  std::filesystem::path data_dir;  ///< required
  /// Robot backend: "sim" or "bridge:HOST:PORT" (server/robot_backend.h).
  std::string robot = "sim";
  /// Scale of the simulated camera's images (1 = 640x480; tests use 0.25); sim backend only.
  double camera_scale = 1.0;
  uint32_t robot_seed = 1;
  /// Simulation only: mount the wrist camera off its nominal extrinsics by exactly this much
  /// (a random direction and axis drawn from `sim_mount_seed`), so that hand-eye calibration
  /// has something to find. Poses are still reported through the nominal (or calibrated) X_EC.
  double sim_mount_error_mm = 0;
  double sim_mount_error_deg = 0;
  uint32_t sim_mount_seed = 1;
  int max_message_bytes = 64 << 20;
  /// Training jobs that may run at once (the "training" lane's workers), >= 1.
  int training_jobs = 1;
  /// Memory budget of the model cache (ModelRegistry), bytes.
  int64_t model_cache_bytes = int64_t{2} << 30;
  /// LibTorch intra-op threads for training and inference (process-wide), >= 1.
  int torch_threads = 2;
  /// Where the networks run, for training and inference: "cpu", "cuda" or "cuda:N" (a CUDA
  /// LibTorch build; README, GPU builds). Start fails with FAILED_PRECONDITION if it is not there.
  std::string torch_device = "cpu";
  /// How many nice levels the training lane's threads run below the rest of the server
  /// (server/thread_priority.h), 0..19; 0 runs training at the interactive calls' priority.
  int training_nice = 10;
  /// Training jobs use fewer threads (down to 1) while other processes keep cores busy, and
  /// torch_threads again when they are free (core/training/thread_governor.h). false: always
  /// torch_threads.
  bool adaptive_training_threads = true;
  /// TLS and the bearer token (server/auth.h); default: plaintext, no token.
  SecurityOptions security;
  /// host:port of the Prometheus metrics endpoint (server/metrics.h), http://HOST:PORT/metrics;
  /// port 0 picks a free port (see DonServer::metrics_port()); empty: no metrics endpoint.
  std::string metrics_address = "127.0.0.1:0";
  /// Serve a non-loopback `address` without a token and without TLS (anyone who can reach it
  /// could then move the robot); without this, Start refuses such an address.
  bool allow_insecure_remote = false;
  /// Open WatchJob + WatchTraining streams, of the whole server and of one client host (each
  /// holds a server thread); the next one is RESOURCE_EXHAUSTED (server/stream_limiter.h).
  StreamLimits watch_streams;
  /// Uploaded images of the descriptor calls (ComputeDescriptors, FindBestMatch,
  /// SetReference) may have at most this many times the pixels of the model's training
  /// resolution (core/model/model_resolution.h, MaxInputPixels); more is INVALID_ARGUMENT,
  /// checked before the image is copied. In (0, 1024].
  double max_image_pixels_factor = 4;
  /// Dynamic batching of each model's descriptor inference (server/descriptor_batcher.h):
  /// max_batch (1: no batching, calls one at a time), max_delay and the bounded queue.
  DescriptorBatcherOptions descriptor_batching;
  /// "" (or "sqlite"): jobs in <data_dir>/don.db. A libpq URI (postgresql://USER@HOST:PORT/DB):
  /// the shared queue of several servers (jobs only; scenes and models stay in don.db).
  std::string job_store;
  /// This server among those sharing a job store (claims record it, with a random suffix per
  /// process). Empty: the host name. Give each server its own (e.g. the pod name).
  std::string server_id;
  /// The robot this server owns; robot jobs submitted here run only on a server with this id.
  /// Empty: "bridge:HOST:PORT" for a bridge, "sim@<server_id>" for the simulator.
  std::string robot_id;
  /// Shared job store: a claim's lease without a heartbeat (a dead server's jobs are
  /// re-claimed this long after its last heartbeat), in [1000, 600000] ms.
  int job_lease_ms = 15000;
  /// Shared job store: the host name or address other servers reach this one at, where its
  /// data-parallel training jobs' rank 0 hosts their rendezvous (server/training_runner.h; a
  /// free port each time). The default, loopback, serves servers on this host only.
  std::string advertise_host = "127.0.0.1";
};

class DonServer {
 public:
  /// Opens the data directory (recovering jobs of a previous process), builds the robot and
  /// starts serving. INVALID_ARGUMENT for a malformed address (server/listen_address.h) or a
  /// non-loopback one without token or TLS (unless `allow_insecure_remote`),
  /// FAILED_PRECONDITION if another server holds the data directory, UNAVAILABLE if the
  /// address cannot be bound (SO_REUSEPORT is off, so a port another server listens on cannot).
  static absl::StatusOr<std::unique_ptr<DonServer>> Start(const ServerOptions& options);
  ~DonServer();

  /// The bound port.
  int port() const { return port_; }
  /// The bound port of the metrics endpoint; 0 without one.
  int metrics_port() const { return metrics_port_; }
  /// Stops running jobs (they end INTERRUPTED), stops accepting calls, lets calls in flight
  /// finish within `grace` (with gRPC 1.51 this takes the whole `grace` while idle clients stay
  /// connected) and releases the data directory.
  void Shutdown(std::chrono::milliseconds grace = std::chrono::seconds(5));

 private:
  struct State;
  DonServer() = default;

  std::unique_ptr<State> state_;
  std::unique_ptr<grpc::Server> server_;
  std::atomic<bool> stopping_{false};
  int port_ = 0;
  int metrics_port_ = 0;
};

}  // namespace don::server
