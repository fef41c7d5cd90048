#include "server/metrics.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netdb.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <functional>
#include <iterator>
#include <map>
#include <mutex>
#include <set>
#include <sstream>
#include <thread>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"
#include "prometheus/collectable.h"
#include "prometheus/counter.h"
#include "prometheus/text_serializer.h"
#include "prometheus/family.h"
#include "prometheus/gauge.h"
#include "prometheus/histogram.h"
#include "prometheus/metric_family.h"
#include "prometheus/registry.h"
#include "proto/don/v1/grasping.pb.h"
#include "server/job_queue.h"
#include "server/listen_address.h"
#include "server/model_registry.h"
#include "server/resource_names.h"
#include "server/status_mapping.h"

namespace don::server {
namespace {

prometheus::ClientMetric GaugeSample(double value,
                                     std::vector<prometheus::ClientMetric::Label> labels = {}) {
  prometheus::ClientMetric metric;
  metric.label = std::move(labels);
  metric.gauge.value = value;
  return metric;
}

prometheus::ClientMetric CounterSample(double value) {
  prometheus::ClientMetric metric;
  metric.counter.value = value;
  return metric;
}

prometheus::MetricFamily Family(std::string name, std::string help, prometheus::MetricType type) {
  prometheus::MetricFamily family;
  family.name = std::move(name);
  family.help = std::move(help);
  family.type = type;
  return family;
}

/// The gauges read from the job queue and the model cache at each scrape.
class SourcesCollectable final : public prometheus::Collectable {
 public:
  void Set(JobQueue* queue, ModelRegistry* registry) {
    std::lock_guard<std::mutex> lock(mutex_);
    queue_ = queue;
    registry_ = registry;
  }

  std::vector<prometheus::MetricFamily> Collect() const override {
    std::lock_guard<std::mutex> lock(mutex_);
    std::vector<prometheus::MetricFamily> families;
    if (queue_ != nullptr) {
      prometheus::MetricFamily jobs =
          Family("don_jobs", "Jobs in the job store, by type and state.",
                 prometheus::MetricType::Gauge);
      // A store error leaves the family empty for this scrape rather than failing it.
      if (absl::StatusOr<std::vector<JobCount>> counts = queue_->Counts(); counts.ok()) {
        for (const JobCount& count : *counts) {
          jobs.metric.push_back(GaugeSample(static_cast<double>(count.count),
                                            {{"state", JobStateName(count.state)},
                                             {"type", count.type}}));
        }
      }
      families.push_back(std::move(jobs));
    }
    if (registry_ != nullptr) {
      const ModelRegistryStats stats = registry_->stats();
      prometheus::MetricFamily models =
          Family("don_model_cache_resident_models", "Models held in memory by the model cache.",
                 prometheus::MetricType::Gauge);
      models.metric.push_back(GaugeSample(stats.resident_models));
      families.push_back(std::move(models));
      prometheus::MetricFamily bytes = Family(
          "don_model_cache_resident_bytes",
          "Estimated memory of each model held by the model cache (its weight file), bytes.",
          prometheus::MetricType::Gauge);
      for (const auto& [id, model_bytes] : registry_->ResidentModels()) {
        bytes.metric.push_back(
            GaugeSample(static_cast<double>(model_bytes), {{"model", MakeName("models", id)}}));
      }
      families.push_back(std::move(bytes));
      prometheus::MetricFamily depth =
          Family("don_descriptor_queue_depth",
                 "Calls waiting for each resident model's descriptor network.",
                 prometheus::MetricType::Gauge);
      for (const auto& [id, waiting] : registry_->QueueDepths()) {
        depth.metric.push_back(
            GaugeSample(static_cast<double>(waiting), {{"model", MakeName("models", id)}}));
      }
      families.push_back(std::move(depth));
      const std::pair<const char*, int64_t> counters[] = {
          {"loads", stats.loads}, {"hits", stats.hits}, {"evictions", stats.evictions}};
      for (const auto& [what, value] : counters) {
        prometheus::MetricFamily family =
            Family(absl::StrCat("don_model_cache_", what, "_total"),
                   absl::StrCat("Model cache ", what, " since the server started."),
                   prometheus::MetricType::Counter);
        family.metric.push_back(CounterSample(static_cast<double>(value)));
        families.push_back(std::move(family));
      }
    }
    return families;
  }

 private:
  mutable std::mutex mutex_;
  JobQueue* queue_ = nullptr;
  ModelRegistry* registry_ = nullptr;
};

/// Times one call from its creation (the call's arrival) to the status it sends.
class RpcInterceptor final : public grpc::experimental::Interceptor {
 public:
  RpcInterceptor(ServerMetrics* metrics, std::string method)
      : metrics_(metrics), method_(std::move(method)), start_(std::chrono::steady_clock::now()) {}

  void Intercept(grpc::experimental::InterceptorBatchMethods* methods) override {
    if (methods->QueryInterceptionHookPoint(
            grpc::experimental::InterceptionHookPoints::PRE_SEND_STATUS)) {
      const std::chrono::duration<double> elapsed = std::chrono::steady_clock::now() - start_;
      metrics_->RecordRpc(method_, methods->GetSendStatus().error_code(), elapsed.count());
    }
    methods->Proceed();
  }

 private:
  ServerMetrics* metrics_;
  std::string method_;
  std::chrono::steady_clock::time_point start_;
};

class RpcInterceptorFactory final
    : public grpc::experimental::ServerInterceptorFactoryInterface {
 public:
  explicit RpcInterceptorFactory(ServerMetrics* metrics) : metrics_(metrics) {}
  grpc::experimental::Interceptor* CreateServerInterceptor(
      grpc::experimental::ServerRpcInfo* info) override {
    return new RpcInterceptor(metrics_, info->method() != nullptr ? info->method() : "");
  }

 private:
  ServerMetrics* metrics_;
};

/// The HTTP side: GET /metrics answers `render()` (text exposition format 0.0.4), anything else
/// 404; one connection at a time, each closed after its answer. (prometheus-cpp's own Exposer
/// runs civetweb, whose threads get a fixed small stack that LibTorch's static TLS does not fit
/// in: pthread_create fails in this process.)
class MetricsHttpServer {
 public:
  static absl::StatusOr<std::unique_ptr<MetricsHttpServer>> Start(
      const std::string& address, std::function<std::string()> render) {
    DON_ASSIGN_OR_RETURN(const ListenAddress parsed,
                         ParseListenAddress(address, "--metrics_address"));
    const std::string host = parsed.host;
    const std::string port_text = std::to_string(parsed.port);
    addrinfo hints{};
    hints.ai_family = AF_UNSPEC;
    hints.ai_socktype = SOCK_STREAM;
    hints.ai_flags = AI_PASSIVE | AI_NUMERICSERV;
    addrinfo* found = nullptr;
    if (const int error = getaddrinfo(host.empty() ? nullptr : host.c_str(), port_text.c_str(),
                                      &hints, &found);
        error != 0) {
      return absl::InvalidArgumentError(absl::StrCat("metrics address \"", address,
                                                     "\": ", gai_strerror(error)));
    }
    int fd = -1;
    std::string bind_error = "no address";
    for (addrinfo* candidate = found; candidate != nullptr && fd < 0;
         candidate = candidate->ai_next) {
      fd = socket(candidate->ai_family, candidate->ai_socktype | SOCK_CLOEXEC, 0);
      if (fd < 0) continue;
      const int one = 1;  // SO_REUSEADDR only (TIME_WAIT); never SO_REUSEPORT
      setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof(one));
      if (bind(fd, candidate->ai_addr, candidate->ai_addrlen) != 0 || listen(fd, 16) != 0) {
        bind_error = std::strerror(errno);
        close(fd);
        fd = -1;
      }
    }
    freeaddrinfo(found);
    if (fd < 0) {
      return absl::UnavailableError(
          absl::StrCat("cannot serve metrics on ", address, ": ", bind_error));
    }
    sockaddr_storage bound{};
    socklen_t length = sizeof(bound);
    getsockname(fd, reinterpret_cast<sockaddr*>(&bound), &length);
    std::unique_ptr<MetricsHttpServer> server(new MetricsHttpServer());
    server->listen_fd_ = fd;
    server->port_ = ntohs(bound.ss_family == AF_INET6
                              ? reinterpret_cast<sockaddr_in6*>(&bound)->sin6_port
                              : reinterpret_cast<sockaddr_in*>(&bound)->sin_port);
    server->render_ = std::move(render);
    if (pipe2(server->wake_, O_CLOEXEC) != 0) {
      return absl::InternalError(absl::StrCat("pipe: ", std::strerror(errno)));
    }
    server->thread_ = std::thread([raw = server.get()] { raw->Loop(); });
    return server;
  }

  ~MetricsHttpServer() {
    if (thread_.joinable()) {
      const char byte = 0;
      [[maybe_unused]] const ssize_t written = write(wake_[1], &byte, 1);
      thread_.join();
    }
    for (int fd : {listen_fd_, wake_[0], wake_[1]}) {
      if (fd >= 0) close(fd);
    }
  }

  int port() const { return port_; }

 private:
  MetricsHttpServer() = default;

  void Loop() {
    while (true) {
      pollfd fds[2] = {{listen_fd_, POLLIN, 0}, {wake_[0], POLLIN, 0}};
      if (poll(fds, 2, -1) < 0) {
        if (errno == EINTR) continue;
        return;
      }
      if (fds[1].revents != 0) return;
      if ((fds[0].revents & POLLIN) == 0) continue;
      const int connection = accept4(listen_fd_, nullptr, nullptr, SOCK_CLOEXEC);
      if (connection < 0) continue;
      Answer(connection);
      close(connection);
    }
  }

  void Answer(int connection) {
    const timeval timeout{2, 0};  // a silent client cannot hold the endpoint longer
    setsockopt(connection, SOL_SOCKET, SO_RCVTIMEO, &timeout, sizeof(timeout));
    setsockopt(connection, SOL_SOCKET, SO_SNDTIMEO, &timeout, sizeof(timeout));
    std::string request;
    char buffer[2048];
    while (request.find("\r\n\r\n") == std::string::npos && request.size() < 16384) {
      const ssize_t got = recv(connection, buffer, sizeof(buffer), 0);
      if (got <= 0) return;
      request.append(buffer, static_cast<size_t>(got));
    }
    const std::string line = request.substr(0, request.find("\r\n"));
    std::string status = "404 Not Found", type = "text/plain", body = "not found; try /metrics\n";
    if (line.rfind("GET /metrics ", 0) == 0 || line.rfind("GET /metrics? ", 0) == 0) {
      status = "200 OK";
      type = "text/plain; version=0.0.4; charset=utf-8";
      body = render_();
    } else if (line.rfind("GET ", 0) != 0) {
      status = "405 Method Not Allowed";
      body = "only GET\n";
    }
    const std::string response =
        absl::StrCat("HTTP/1.1 ", status, "\r\nContent-Type: ", type,
                     "\r\nContent-Length: ", body.size(), "\r\nConnection: close\r\n\r\n", body);
    size_t sent = 0;
    while (sent < response.size()) {
      const ssize_t wrote =
          send(connection, response.data() + sent, response.size() - sent, MSG_NOSIGNAL);
      if (wrote <= 0) return;
      sent += static_cast<size_t>(wrote);
    }
  }

  int listen_fd_ = -1;
  int wake_[2] = {-1, -1};
  int port_ = 0;
  std::function<std::string()> render_;
  std::thread thread_;
};

}  // namespace

struct ServerMetrics::Impl {
  std::shared_ptr<prometheus::Registry> registry = std::make_shared<prometheus::Registry>();
  std::shared_ptr<SourcesCollectable> sources = std::make_shared<SourcesCollectable>();
  prometheus::Family<prometheus::Counter>* rpc_requests = nullptr;
  prometheus::Family<prometheus::Histogram>* rpc_duration = nullptr;
  prometheus::Family<prometheus::Gauge>* training_step = nullptr;
  prometheus::Family<prometheus::Gauge>* training_steps_per_second = nullptr;
  prometheus::Family<prometheus::Gauge>* training_loss = nullptr;
  prometheus::Histogram* descriptor_batch_size = nullptr;
  prometheus::Family<prometheus::Histogram>* grasp_stage = nullptr;
  std::mutex methods_mutex;
  std::set<std::string, std::less<>> methods;  // names with their own label (kMaxMethods)
  // Last: stops serving before the registry it reads goes.
  std::unique_ptr<MetricsHttpServer> http;
};

absl::StatusOr<std::unique_ptr<ServerMetrics>> ServerMetrics::Create(const std::string& address) {
  std::unique_ptr<ServerMetrics> metrics(new ServerMetrics());
  metrics->impl_ = std::make_unique<Impl>();
  Impl& impl = *metrics->impl_;
  impl.rpc_requests = &prometheus::BuildCounter()
                           .Name("don_rpc_requests_total")
                           .Help("Finished RPCs by method and gRPC status code.")
                           .Register(*impl.registry);
  impl.rpc_duration = &prometheus::BuildHistogram()
                           .Name("don_rpc_duration_seconds")
                           .Help("RPC latency (a stream: its whole life) by method and gRPC "
                                 "status code, seconds.")
                           .Register(*impl.registry);
  impl.training_step = &prometheus::BuildGauge()
                            .Name("don_training_step")
                            .Help("Last reported step of each training job.")
                            .Register(*impl.registry);
  impl.training_steps_per_second = &prometheus::BuildGauge()
                                        .Name("don_training_steps_per_second")
                                        .Help("Training speed of each training job, steps/s.")
                                        .Register(*impl.registry);
  impl.training_loss = &prometheus::BuildGauge()
                            .Name("don_training_loss")
                            .Help("Loss of the last reported step of each training job.")
                            .Register(*impl.registry);
  impl.descriptor_batch_size =
      &prometheus::BuildHistogram()
           .Name("don_descriptor_batch_size")
           .Help("Images per forward pass of the descriptor network (dynamic batching).")
           .Register(*impl.registry)
           .Add({}, prometheus::Histogram::BucketBoundaries{1, 2, 4, 8, 16, 32, 64});
  impl.grasp_stage = &prometheus::BuildHistogram()
                          .Name("don_grasp_stage_seconds")
                          .Help("GraspPoint time by stage (successful calls), seconds.")
                          .Register(*impl.registry);
  Impl* raw = &impl;
  DON_ASSIGN_OR_RETURN(impl.http, MetricsHttpServer::Start(address, [raw] {
                         std::vector<prometheus::MetricFamily> families = raw->registry->Collect();
                         std::vector<prometheus::MetricFamily> sources = raw->sources->Collect();
                         families.insert(families.end(), std::make_move_iterator(sources.begin()),
                                         std::make_move_iterator(sources.end()));
                         std::ostringstream out;
                         prometheus::TextSerializer().Serialize(out, families);
                         return out.str();
                       }));
  metrics->port_ = impl.http->port();
  return metrics;
}

ServerMetrics::~ServerMetrics() = default;

void ServerMetrics::SetSources(JobQueue* queue, ModelRegistry* registry) {
  impl_->sources->Set(queue, registry);
}

std::unique_ptr<grpc::experimental::ServerInterceptorFactoryInterface>
ServerMetrics::MakeInterceptorFactory() {
  return std::make_unique<RpcInterceptorFactory>(this);
}

namespace {

// 1 ms .. ~65 s in factors of 2: descriptor calls take tens of ms, GraspPoint seconds.
const prometheus::Histogram::BucketBoundaries& SecondsBuckets() {
  static const prometheus::Histogram::BucketBoundaries kBuckets = [] {
    prometheus::Histogram::BucketBoundaries buckets;
    for (double bound = 0.001; bound < 70; bound *= 2) buckets.push_back(bound);
    return buckets;
  }();
  return kBuckets;
}

}  // namespace

void ServerMetrics::RecordRpc(std::string_view method, grpc::StatusCode code, double seconds) {
  std::string label(method);
  {
    std::lock_guard<std::mutex> lock(impl_->methods_mutex);
    if (impl_->methods.count(method) == 0) {
      if (static_cast<int>(impl_->methods.size()) < kMaxMethods) {
        impl_->methods.insert(label);
      } else {
        label = "other";
      }
    }
  }
  const prometheus::Labels labels = {{"method", label}, {"code", GrpcCodeName(code)}};
  impl_->rpc_requests->Add(labels).Increment();
  impl_->rpc_duration->Add(labels, SecondsBuckets()).Observe(seconds);
}

void ServerMetrics::RecordTrainingProgress(const std::string& job, int step,
                                           double steps_per_second, double loss) {
  const prometheus::Labels labels = {{"job", job}};
  impl_->training_step->Add(labels).Set(step);
  impl_->training_steps_per_second->Add(labels).Set(steps_per_second);
  impl_->training_loss->Add(labels).Set(loss);
}

void ServerMetrics::RecordDescriptorBatch(int batch_size) {
  impl_->descriptor_batch_size->Observe(batch_size);
}

void ServerMetrics::RecordGraspLatency(const v1::GraspPointLatency& latency) {
  const std::pair<const char*, double> stages[] = {
      {"capture", latency.capture_s()},
      {"inference", latency.inference_s()},
      {"matching", latency.matching_s()},
      {"triangulation", latency.triangulation_s()},
      {"planning", latency.planning_s()},
      {"execution", latency.execution_s()},
      {"rescan", latency.rescan_s()},
      {"total", latency.total_s()}};
  for (const auto& [stage, seconds] : stages) {
    impl_->grasp_stage->Add({{"stage", stage}}, SecondsBuckets()).Observe(seconds);
  }
}

}  // namespace don::server
