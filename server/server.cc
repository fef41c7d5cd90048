#include "server/server.h"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <future>
#include <thread>

#include "absl/strings/str_cat.h"
#include "core/calib/robot_calibration.h"
#include "core/common/status_macros.h"
#include "core/model/descriptor_model.h"
#include "core/sim/object_library.h"
#include "core/sim/world.h"
#include "core/sim_robot/sim_robot.h"
#include "core/training/distributed.h"
#include "grpcpp/ext/proto_server_reflection_plugin.h"
#include "grpcpp/health_check_service_interface.h"
#include "grpcpp/server_builder.h"
#include "server/calibration_runner.h"
#include "server/calibration_service.h"
#include "server/calibration_store.h"
#include "server/descriptor_service.h"
#include "server/grasping_service.h"
#include "server/job_queue.h"
#include "server/job_service.h"
#include "server/job_store.h"
#include "server/listen_address.h"
#include "server/log.h"
#include "server/metrics.h"
#include "server/model_registry.h"
#include "server/model_service.h"
#include "server/model_store.h"
#include "server/postgres_db.h"
#include "server/postgres_job_store.h"
#include "server/reference_store.h"
#include "server/remote_robot.h"
#include "server/resource_names.h"
#include "server/robot_backend.h"
#include "server/robot_owner.h"
#include "server/robot_service.h"
#include "server/scene_collector.h"
#include "server/scene_processing.h"
#include "server/scene_service.h"
#include "server/scene_store.h"
#include "server/sqlite_db.h"
#include "server/stream_limiter.h"
#include "server/thread_priority.h"
#include "server/training_runner.h"
#include "server/training_service.h"

namespace don::server {
namespace fs = std::filesystem;

// Members in construction order (destroyed in reverse).
struct DonServer::State {
  int lock_fd = -1;
  std::unique_ptr<SqlDb> db;  // the registry's: the data root's SQLite file, or PostgreSQL
  std::unique_ptr<JobStore> jobs;
  std::unique_ptr<SceneStore> scenes;
  std::unique_ptr<ModelStore> models;
  std::unique_ptr<ReferenceStore> references;
  std::unique_ptr<CalibrationStore> calibration;
  std::unique_ptr<robot::Robot> robot;
  robot::SimRobot* sim_robot = nullptr;  ///< `robot` when the backend is the simulator
  std::unique_ptr<RobotOwner> owner;
  std::unique_ptr<SceneCollector> collector;
  std::unique_ptr<TrainingRunner> trainer;
  std::unique_ptr<SceneProcessingRunner> processor;
  std::unique_ptr<CalibrationRunner> calibrator;
  std::unique_ptr<JobQueue> queue;
  std::unique_ptr<ModelRegistry> registry;
  std::unique_ptr<StreamLimiter> watch_streams;  // before the services that hold its slots
  std::unique_ptr<RobotServiceImpl> robot_service;
  std::unique_ptr<SceneServiceImpl> scene_service;
  std::unique_ptr<JobServiceImpl> job_service;
  std::unique_ptr<TrainingServiceImpl> training_service;
  std::unique_ptr<ModelServiceImpl> model_service;
  std::unique_ptr<DescriptorServiceImpl> descriptor_service;
  std::unique_ptr<GraspingServiceImpl> grasping_service;
  std::unique_ptr<CalibrationServiceImpl> calibration_service;
  // Last, so destroyed first: its scrapes read the queue and the registry.
  std::unique_ptr<ServerMetrics> metrics;

  // Start's steps after the options are checked and the metrics endpoint is up, in order; each
  // fills the members it names.

  /// The LOCK, don.db, the job store and the scene, model, reference and calibration stores.
  absl::Status OpenStores(const ServerOptions& options, bool shared_jobs);
  /// The robot: the simulator over an empty table (collection jobs place objects), or a remote
  /// robot behind a RobotBridge (collection jobs scan its table as it is). Fills `robot` (and
  /// `sim_robot`), with the stored calibration applied, and its `owner`; returns the workspace
  /// centre the collectors, the calibration and the grasp viewpoints aim at.
  absl::StatusOr<Eigen::Vector3d> ConnectRobot(const ServerOptions& options,
                                               const RobotBackendSpec& backend);
  /// The scene collector, the training runner (reporting to `metrics`) and the scene processor.
  absl::Status CreateRunners(const ServerOptions& options,
                             const Eigen::Vector3d& workspace_centre_W);
  /// The job queue with its lanes and job types (`calibrator` among them), started: jobs of a
  /// previous process are recovered here.
  absl::Status StartJobQueue(const ServerOptions& options, const RobotBackendSpec& backend,
                             const Eigen::Vector3d& workspace_centre_W);
  /// The model cache, which serves only models the queue's finished jobs produced.
  void CreateRegistry(const ServerOptions& options);
  /// The gRPC service implementations (and the WatchJob/WatchTraining stream limiter).
  void CreateServices(const ServerOptions& options, const Eigen::Vector3d& workspace_centre_W,
                      std::atomic<bool>* stopping);
  /// Builds and starts the gRPC server on options.address with every service, health and
  /// reflection; *server and *port as bound. UNAVAILABLE if the address cannot be bound.
  absl::Status Serve(const ServerOptions& options,
                     const std::shared_ptr<grpc::ServerCredentials>& credentials,
                     std::unique_ptr<grpc::Server>* server, int* port);
  /// The server_started log line.
  void LogStarted(const ServerOptions& options, int port, int metrics_port,
                  bool shared_jobs) const;

  ~State() {
    if (queue) queue->Shutdown();
    if (lock_fd >= 0) close(lock_fd);  // releases the flock
  }
};

namespace {

// `shared`: servers that share a job store may share the directory too (a shared flock, which an
// exclusive one of a SQLite-queue server excludes, and the other way round).
absl::StatusOr<int> LockDataDir(const fs::path& data_dir, bool shared) {
  const fs::path path = data_dir / "LOCK";
  const int fd = open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (fd < 0) {
    return absl::PermissionDeniedError(
        absl::StrCat("cannot open ", path.string(), ": ", std::strerror(errno)));
  }
  if (flock(fd, (shared ? LOCK_SH : LOCK_EX) | LOCK_NB) != 0) {
    close(fd);
    return absl::FailedPreconditionError(
        absl::StrCat("data dir ", data_dir.string(), " is in use by another server"));
  }
  return fd;
}

// The default server id in a shared job queue.
std::string HostName() {
  char name[256] = {};
  if (gethostname(name, sizeof(name) - 1) != 0 || name[0] == '\0') return "don-server";
  return name;
}

// Both addresses parse strictly; a non-loopback gRPC address needs a token or TLS (both, or a
// warning) unless the operator allows it explicitly.
absl::Status CheckListenAddresses(const ServerOptions& options) {
  DON_ASSIGN_OR_RETURN(const ListenAddress address,
                       ParseListenAddress(options.address, "--address"));
  if (!options.metrics_address.empty()) {
    DON_ASSIGN_OR_RETURN(const ListenAddress metrics,
                         ParseListenAddress(options.metrics_address, "--metrics_address"));
    if (!metrics.loopback) {
      LogEvent("metrics_not_loopback",
               {{"metrics_address", options.metrics_address},
                {"note", "the metrics endpoint has no authentication"}},
               LogLevel::kWarning);
    }
  }
  if (address.loopback) return absl::OkStatus();
  const bool token = !options.security.token.empty();
  const bool tls = !options.security.tls_cert_file.empty();
  if (!token && !tls && !options.allow_insecure_remote) {
    return absl::InvalidArgumentError(absl::StrCat(
        "--address=", options.address,
        " is not a loopback address and the server has neither a token (--token_file) nor TLS "
        "(--tls_cert_file/--tls_key_file): anyone who can reach it could move the robot. Add "
        "either, or pass --allow_insecure_remote=true on a trusted network"));
  }
  if (!token || !tls) {
    LogEvent("insecure_remote_address",
             {{"address", options.address},
              {"token", token ? "required" : "off"},
              {"tls", tls ? "on" : "off"},
              {"note", !token && !tls ? "--allow_insecure_remote: plaintext, no token"
                       : !token       ? "no token: any client may call every method"
                                      : "no TLS: the token crosses the network in plaintext"}},
             LogLevel::kWarning);
  }
  return absl::OkStatus();
}

// The checks of Start that need nothing opened, in the order Start makes them; the robot
// backend parsed.
absl::StatusOr<RobotBackendSpec> ValidateServerOptions(const ServerOptions& options) {
  if (options.data_dir.empty()) return absl::InvalidArgumentError("--data_dir is required");
  DON_ASSIGN_OR_RETURN(const RobotBackendSpec backend, ParseRobotBackend(options.robot));
  if (!(options.camera_scale > 0.0 && options.camera_scale <= 1.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("camera_scale is ", options.camera_scale, "; it must be in (0, 1]"));
  }
  if (options.training_jobs < 1 || options.training_jobs > 64) {
    return absl::InvalidArgumentError(
        absl::StrCat("training_jobs is ", options.training_jobs, "; it must be in [1, 64]"));
  }
  if (options.training_nice < 0 || options.training_nice > 19) {
    return absl::InvalidArgumentError(
        absl::StrCat("training_nice is ", options.training_nice, "; it must be in [0, 19]"));
  }
  if (options.torch_threads < 1 || options.torch_threads > 256) {
    return absl::InvalidArgumentError(
        absl::StrCat("torch_threads is ", options.torch_threads, "; it must be in [1, 256]"));
  }
  DON_RETURN_IF_ERROR(model::CheckDeviceAvailable(options.torch_device));
  DON_RETURN_IF_ERROR(CheckListenAddresses(options));
  if (absl::Status host =
          training::ParseRendezvous(options.advertise_host.find(':') != std::string::npos
                                        ? absl::StrCat("[", options.advertise_host, "]:1")
                                        : absl::StrCat(options.advertise_host, ":1"))
              .status();
      !host.ok() || options.advertise_host.empty()) {
    return absl::InvalidArgumentError(
        absl::StrCat("--advertise_host=", options.advertise_host,
                     " is not a host name or address (e.g. 10.0.0.5 or node0.example)"));
  }
  DON_RETURN_IF_ERROR(ValidateStreamLimits(options.watch_streams));
  if (!(options.max_image_pixels_factor > 0 && options.max_image_pixels_factor <= 1024)) {
    return absl::InvalidArgumentError(absl::StrCat("--max_image_pixels_factor is ",
                                                   options.max_image_pixels_factor,
                                                   "; it must be in (0, 1024]"));
  }
  DON_RETURN_IF_ERROR(ValidateDescriptorBatcherOptions(options.descriptor_batching));
  return backend;
}

}  // namespace

absl::StatusOr<std::unique_ptr<DonServer>> DonServer::Start(const ServerOptions& options) {
  DON_ASSIGN_OR_RETURN(const RobotBackendSpec backend, ValidateServerOptions(options));
  // TLS files and the token are checked before anything is opened.
  DON_ASSIGN_OR_RETURN(const std::shared_ptr<grpc::ServerCredentials> credentials,
                       MakeServerCredentials(options.security));
  std::error_code error;
  fs::create_directories(options.data_dir, error);
  if (error) {
    return absl::PermissionDeniedError(
        absl::StrCat("cannot create data dir ", options.data_dir.string(), ": ", error.message()));
  }
  std::unique_ptr<DonServer> server(new DonServer());
  server->state_ = std::make_unique<State>();
  State& state = *server->state_;
  if (!options.metrics_address.empty()) {
    DON_ASSIGN_OR_RETURN(state.metrics, ServerMetrics::Create(options.metrics_address));
    server->metrics_port_ = state.metrics->port();
  }
  const bool shared_jobs = IsPostgresUri(options.job_store);
  DON_RETURN_IF_ERROR(state.OpenStores(options, shared_jobs));
  DON_ASSIGN_OR_RETURN(const Eigen::Vector3d workspace_centre_W,
                       state.ConnectRobot(options, backend));
  DON_RETURN_IF_ERROR(state.CreateRunners(options, workspace_centre_W));
  DON_RETURN_IF_ERROR(state.StartJobQueue(options, backend, workspace_centre_W));
  state.CreateRegistry(options);
  state.CreateServices(options, workspace_centre_W, &server->stopping_);
  DON_RETURN_IF_ERROR(state.Serve(options, credentials, &server->server_, &server->port_));
  state.LogStarted(options, server->port_, server->metrics_port_, shared_jobs);
  return server;
}

absl::Status DonServer::State::OpenStores(const ServerOptions& options, bool shared_jobs) {
  if (!shared_jobs && !options.job_store.empty() && options.job_store != "sqlite") {
    return absl::InvalidArgumentError(
        absl::StrCat("--job_store=", options.job_store,
                     ": give sqlite (the default) or a postgresql://USER@HOST:PORT/DATABASE URI"));
  }
  if (options.job_lease_ms < 1000 || options.job_lease_ms > 600000) {
    return absl::InvalidArgumentError(absl::StrCat(
        "job lease is ", options.job_lease_ms, " ms; it must be in [1000, 600000] ms"));
  }
  DON_ASSIGN_OR_RETURN(lock_fd, LockDataDir(options.data_dir, shared_jobs));
  if (shared_jobs) {
    // The queue and the registry of scenes and models both live in the shared database, so
    // that every server sees what any of them stored (the files: the shared data root).
    PostgresJobStoreOptions store_options;
    store_options.uri = options.job_store;
    DON_ASSIGN_OR_RETURN(jobs, PostgresJobStore::Create(store_options));
    DON_ASSIGN_OR_RETURN(db, PostgresDb::Open(options.job_store));
  } else {
    DON_ASSIGN_OR_RETURN(std::unique_ptr<SqliteDb> sqlite,
                         SqliteDb::Open(options.data_dir / "don.db"));
    DON_ASSIGN_OR_RETURN(jobs, JobStore::Create(sqlite.get()));
    db = std::move(sqlite);
  }
  // With a shared directory, leftover staging folders may be another server's scans in progress.
  DON_ASSIGN_OR_RETURN(scenes, SceneStore::Create(db.get(), options.data_dir / "scenes",
                                                  /*remove_leftovers=*/!shared_jobs));
  DON_ASSIGN_OR_RETURN(models, ModelStore::Create(db.get(), options.data_dir / "models"));
  DON_ASSIGN_OR_RETURN(references, ReferenceStore::Create(options.data_dir / "references"));
  DON_ASSIGN_OR_RETURN(calibration, CalibrationStore::Create(options.data_dir / "calibration"));
  return absl::OkStatus();
}

absl::StatusOr<Eigen::Vector3d> DonServer::State::ConnectRobot(const ServerOptions& options,
                                                               const RobotBackendSpec& backend) {
  Eigen::Vector3d workspace_centre_W;
  if (!(options.sim_mount_error_mm >= 0 && options.sim_mount_error_mm <= 100 &&
        options.sim_mount_error_deg >= 0 && options.sim_mount_error_deg <= 30)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "sim mount error ", options.sim_mount_error_mm, " mm, ", options.sim_mount_error_deg,
        " deg: it must be in [0, 100] mm and [0, 30] deg"));
  }
  const bool mount_error = options.sim_mount_error_mm > 0 || options.sim_mount_error_deg > 0;
  if (backend.kind == RobotBackendSpec::Kind::kSim) {
    SimRobotBackendOptions sim_options;
    sim_options.camera_scale = options.camera_scale;
    sim_options.seed = options.robot_seed;
    if (mount_error) {
      sim_options.true_X_EC = calib::PerturbedMount(
          robot::SimRobotOptions::DefaultX_EC(), options.sim_mount_error_mm * 1e-3,
          options.sim_mount_error_deg * M_PI / 180, options.sim_mount_seed);
    }
    DON_ASSIGN_OR_RETURN(std::unique_ptr<robot::SimRobot> sim, MakeSimRobot(sim_options));
    sim_robot = sim.get();
    workspace_centre_W = sim->world().workspace_centre_W();
    robot = std::move(sim);
  } else {
    if (mount_error) {
      return absl::InvalidArgumentError(
          "sim_mount_error_mm / sim_mount_error_deg apply to the simulated robot only, not to "
          "--robot=bridge:...");
    }
    RemoteRobotOptions remote_options;
    remote_options.address = backend.bridge_address;
    remote_options.max_receive_message_bytes = options.max_message_bytes;
    DON_ASSIGN_OR_RETURN(std::unique_ptr<RemoteRobot> remote, RemoteRobot::Create(remote_options));
    LogEvent("robot_bridge_connected", {{"bridge", backend.bridge_address},
                                        {"robot_name", remote->robot_name()}});
    workspace_centre_W = remote->workspace_centre_W();
    robot = std::move(remote);
  }
  DON_RETURN_IF_ERROR(ApplyStoredCalibration(*calibration, *robot));
  owner = std::make_unique<RobotOwner>(robot.get());
  return workspace_centre_W;
}

absl::Status DonServer::State::CreateRunners(const ServerOptions& options,
                                             const Eigen::Vector3d& workspace_centre_W) {
  DON_ASSIGN_OR_RETURN(sim::ObjectLibrary library, sim::ObjectLibrary::Create());
  collector = std::make_unique<SceneCollector>(owner.get(), sim_robot, std::move(library),
                                               scenes.get(), workspace_centre_W);

  trainer = std::make_unique<TrainingRunner>(scenes.get(), models.get(), options.torch_threads,
                                             options.torch_device);
  if (metrics) {
    ServerMetrics* server_metrics = metrics.get();
    trainer->set_progress_observer(
        [server_metrics](const std::string& job_id, const training::TrainingProgress& progress) {
          server_metrics->RecordTrainingProgress(MakeName("jobs", job_id), progress.step,
                                                 progress.steps_per_second, progress.loss);
        });
  }

  processor = std::make_unique<SceneProcessingRunner>(scenes.get(), options.torch_threads);
  return absl::OkStatus();
}

absl::Status DonServer::State::StartJobQueue(const ServerOptions& options,
                                             const RobotBackendSpec& backend,
                                             const Eigen::Vector3d& workspace_centre_W) {
  QueueOptions queue_options;
  const std::string server_id = options.server_id.empty() ? HostName() : options.server_id;
  queue_options.owner = absl::StrCat(server_id, "/", NewId());
  std::string robot_id = options.robot_id;
  if (robot_id.empty()) {
    robot_id = backend.kind == RobotBackendSpec::Kind::kSim
                   ? absl::StrCat("sim@", server_id)
                   : absl::StrCat("bridge:", backend.bridge_address);
  }
  queue_options.robot_route = absl::StrCat("robot:", robot_id);
  queue_options.lease_ms = options.job_lease_ms;
  queue_options.poll_ms = std::min(1000, options.job_lease_ms / 3);
  DON_ASSIGN_OR_RETURN(queue, JobQueue::Create(jobs.get(),
                                               {{"robot", 1},
                                                {"training", options.training_jobs},
                                                {"processing", 1}},
                                               queue_options));
  SceneCollector* scene_collector = collector.get();
  JobTypeOptions robot_job;
  robot_job.lane = "robot";
  robot_job.interrupt_on_restart = true;  // robot work is never resumed
  robot_job.needs_robot = true;           // only this server's robot runs it
  DON_RETURN_IF_ERROR(queue->RegisterType(
      kCollectScenesJobType, robot_job,
      [scene_collector](JobContext& context) { return scene_collector->Run(context); }));
  TrainingRunner* training_runner = trainer.get();
  training_runner->set_adaptive_threads(options.adaptive_training_threads);
  JobTypeOptions training_job;
  training_job.lane = "training";
  training_job.interrupt_on_restart = false;  // resumes from its checkpoint
  // Training yields the CPU to interactive calls (server/thread_priority.h).
  const int training_nice = options.training_nice;
  DON_RETURN_IF_ERROR(queue->RegisterType(
      kTrainModelJobType, training_job, [training_runner, training_nice](JobContext& context) {
        if (absl::Status lowered = LowerThreadPriority(training_nice); !lowered.ok()) {
          LogEvent("training_priority_unchanged", {{"error", lowered.ToString()}},
                   LogLevel::kWarning);
        }
        return training_runner->Run(context);
      }));
  // The ranks of data-parallel training jobs (any server's): never resumed (their rank 0 starts
  // new ones), and claimed before training jobs, which would wait for ranks of their own.
  training_runner->set_distributed(queue.get(), options.advertise_host);
  JobTypeOptions rank_job = training_job;
  rank_job.interrupt_on_restart = true;
  rank_job.claim_first = true;
  DON_RETURN_IF_ERROR(queue->RegisterType(
      kTrainingRankJobType, rank_job, [training_runner, training_nice](JobContext& context) {
        if (absl::Status lowered = LowerThreadPriority(training_nice); !lowered.ok()) {
          LogEvent("training_priority_unchanged", {{"error", lowered.ToString()}},
                   LogLevel::kWarning);
        }
        return training_runner->RunRank(context);
      }));
  SceneProcessingRunner* scene_processor = processor.get();
  JobTypeOptions processing_job;
  processing_job.lane = "processing";
  processing_job.interrupt_on_restart = false;  // idempotent: runs again after a restart
  DON_RETURN_IF_ERROR(queue->RegisterType(
      kProcessSceneJobType, processing_job,
      [scene_processor](JobContext& context) { return scene_processor->Run(context); }));
  calibrator = std::make_unique<CalibrationRunner>(owner.get(), sim_robot, calibration.get(),
                                                   workspace_centre_W);
  CalibrationRunner* calibration_runner = calibrator.get();
  DON_RETURN_IF_ERROR(queue->RegisterType(
      kCalibrateHandEyeJobType, robot_job,
      [calibration_runner](JobContext& context) { return calibration_runner->Run(context); }));
  return queue->Start();
}

void DonServer::State::CreateRegistry(const ServerOptions& options) {
  ModelRegistryOptions registry_options;
  registry_options.budget_bytes = options.model_cache_bytes;
  registry_options.num_threads = options.torch_threads;
  registry_options.device = options.torch_device;
  registry_options.batching = options.descriptor_batching;
  if (ServerMetrics* server_metrics = metrics.get()) {
    registry_options.on_batch = [server_metrics](int size) {
      server_metrics->RecordDescriptorBatch(size);
    };
  }
  ModelStore* model_store = models.get();
  JobQueue* job_queue = queue.get();
  registry = std::make_unique<ModelRegistry>(
      registry_options,
      [model_store, job_queue](const std::string& id) -> absl::StatusOr<fs::path> {
        DON_RETURN_IF_ERROR(FindServableModel(*model_store, *job_queue, id, "model").status());
        DON_ASSIGN_OR_RETURN(const fs::path dir, model_store->ModelDir(id));
        return dir / "model.pt";
      });
  if (metrics) metrics->SetSources(queue.get(), registry.get());
}

void DonServer::State::CreateServices(const ServerOptions& options,
                                      const Eigen::Vector3d& workspace_centre_W,
                                      std::atomic<bool>* stopping) {
  robot_service = std::make_unique<RobotServiceImpl>(owner.get());
  scene_service = std::make_unique<SceneServiceImpl>(queue.get(), scenes.get(), collector.get());
  watch_streams = std::make_unique<StreamLimiter>(options.watch_streams);
  job_service = std::make_unique<JobServiceImpl>(queue.get(), stopping, watch_streams.get());
  training_service = std::make_unique<TrainingServiceImpl>(queue.get(), trainer.get(), stopping,
                                                           watch_streams.get());
  model_service = std::make_unique<ModelServiceImpl>(models.get(), queue.get(), registry.get());
  descriptor_service = std::make_unique<DescriptorServiceImpl>(
      registry.get(), models.get(), queue.get(), scenes.get(), options.max_message_bytes,
      options.max_image_pixels_factor);
  GraspingOptions grasping_options;
  grasping_options.max_image_pixels_factor = options.max_image_pixels_factor;
  grasping_options.viewpoints.target_W = workspace_centre_W;
  if (ServerMetrics* server_metrics = metrics.get()) {
    grasping_options.on_latency = [server_metrics](const v1::GraspPointLatency& latency) {
      server_metrics->RecordGraspLatency(latency);
    };
  }
  grasping_service = std::make_unique<GraspingServiceImpl>(
      grasping_options, registry.get(), models.get(), queue.get(), scenes.get(),
      references.get(), owner.get(), sim_robot);
  calibration_service = std::make_unique<CalibrationServiceImpl>(queue.get(), calibration.get());
}

absl::Status DonServer::State::Serve(const ServerOptions& options,
                                     const std::shared_ptr<grpc::ServerCredentials>& credentials,
                                     std::unique_ptr<grpc::Server>* server, int* port) {
  grpc::EnableDefaultHealthCheckService(true);
  // Without this call, --as-needed linking drops the reflection library and its plugin.
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  builder.AddListeningPort(options.address, credentials, port);
  // A second server on a bound port must fail to start, not share the port's connections.
  builder.AddChannelArgument(GRPC_ARG_ALLOW_REUSEPORT, 0);
  builder.SetMaxReceiveMessageSize(options.max_message_bytes);
  builder.SetMaxSendMessageSize(options.max_message_bytes);
  if (metrics) {
    std::vector<std::unique_ptr<grpc::experimental::ServerInterceptorFactoryInterface>> creators;
    creators.push_back(metrics->MakeInterceptorFactory());
    builder.experimental().SetInterceptorCreators(std::move(creators));
  }
  builder.RegisterService(robot_service.get());
  builder.RegisterService(scene_service.get());
  builder.RegisterService(job_service.get());
  builder.RegisterService(training_service.get());
  builder.RegisterService(model_service.get());
  builder.RegisterService(descriptor_service.get());
  builder.RegisterService(grasping_service.get());
  builder.RegisterService(calibration_service.get());
  *server = builder.BuildAndStart();
  if (!*server || *port == 0) {
    return absl::UnavailableError(absl::StrCat(
        "cannot listen on ", options.address,
        ": the port is in use (another don_server?) or the host is not an address of this machine"));
  }
  grpc::HealthCheckServiceInterface* health = (*server)->GetHealthCheckService();
  if (health != nullptr) {
    for (const char* service :
         {"", "don.v1.RobotService", "don.v1.SceneService", "don.v1.JobService",
          "don.v1.TrainingService", "don.v1.ModelService", "don.v1.DescriptorService",
          "don.v1.GraspingService", "don.v1.CalibrationService"}) {
      health->SetServingStatus(service, true);
    }
  }
  return absl::OkStatus();
}

void DonServer::State::LogStarted(const ServerOptions& options, int port, int metrics_port,
                                  bool shared_jobs) const {
  LogEvent("server_started", {{"address", options.address},
                              {"port", absl::StrCat(port)},
                              {"data_dir", options.data_dir.string()},
                              {"robot", options.robot},
                              {"camera", robot->camera().DebugString()},
                              {"sim_mount_error_mm", absl::StrCat(options.sim_mount_error_mm)},
                              {"sim_mount_error_deg", absl::StrCat(options.sim_mount_error_deg)},
                              {"max_message_bytes", absl::StrCat(options.max_message_bytes)},
                              {"training_jobs", absl::StrCat(options.training_jobs)},
                              {"advertise_host", options.advertise_host},
                              {"model_cache_bytes", absl::StrCat(options.model_cache_bytes)},
                              {"torch_threads", absl::StrCat(options.torch_threads)},
                              {"torch_device", options.torch_device},
                              {"training_nice", absl::StrCat(options.training_nice)},
                              {"adaptive_training_threads",
                               options.adaptive_training_threads ? "on" : "off"},
                              {"metrics_port", absl::StrCat(metrics_port)},
                              {"tls", options.security.tls_cert_file.empty() ? "off" : "on"},
                              {"token", options.security.token.empty() ? "off" : "required"},
                              {"job_store", shared_jobs ? "postgresql" : "sqlite"},
                              {"job_owner", queue->owner()}});
}

void DonServer::Shutdown(std::chrono::milliseconds grace) {
  if (stopping_.exchange(true)) return;
  LogEvent("server_stopping", {{"grace_ms", absl::StrCat(grace.count())}});
  // Jobs stop first (robot jobs end INTERRUPTED within a frame; training checkpoints within a
  // step and is queued again to resume on restart), then the RPCs.
  if (state_ && state_->queue) state_->queue->Shutdown();
  if (server_) {
    if (auto* health = server_->GetHealthCheckService()) health->Shutdown();
    // gRPC 1.51 waits for connected clients to close their connections after its GOAWAY, so
    // with idle clients connected this takes the whole grace period; calls still running
    // then are cancelled. gRPC also waits for every handler to return, so when the grace ends
    // the calls still waiting for a model's network are answered UNAVAILABLE rather than
    // served one batch after another.
    const auto deadline = std::chrono::system_clock::now() + grace;
    std::promise<void> stopped;
    std::thread stop_inference([&, done = stopped.get_future()] {
      if (done.wait_until(deadline) == std::future_status::timeout && state_ &&
          state_->registry) {
        state_->registry->Shutdown();
      }
    });
    server_->Shutdown(deadline);
    server_->Wait();
    stopped.set_value();
    stop_inference.join();
  }
  if (state_ && state_->registry) state_->registry->Shutdown();
  state_.reset();  // closes the database, releases the data directory
  LogEvent("server_stopped", {});
}

DonServer::~DonServer() { Shutdown(std::chrono::milliseconds(0)); }

}  // namespace don::server
