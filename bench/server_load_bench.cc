// Load benchmark of the server's interactive calls (issue 7): N concurrent clients call
// DescriptorService.ComputeDescriptors and FindBestMatch on uploaded images for a fixed window,
// first with no training running ("idle"), then while a training job runs ("busy"). Interactive
// calls must never wait behind training: the target is zero errors and busy p99 within 2x of
// idle p99.
//
//   server_load_bench [--clients=16] [--duration_s=30] [--image_width=160] [--torch_threads=2]
//                     [--server_flags="--flag=value ..."] [--keep_data]
//                     [--compare_batching [--rounds=1] [--batched_flags="..."]
//                      [--seed_data_dir=DIR]]
//
// It starts don_server (the build's) on a free loopback port with a temporary data directory
// holding two small processed scenes (tests/server/training_fixture.h), trains a tiny model
// through the API for the interactive calls, then runs the two phases. The uploads are larger
// than the server's default pixel cap for that model allows, so the bench raises the cap
// (--max_image_pixels_factor, enough for --image_width). The busy phase's
// training job is a real one (cpu-default preset, ResNet-18, 64x48 images, the scenes' own
// size) with more steps than the window can finish; it is cancelled afterwards. Latency is
// measured per call in the client (deadline 30 s each); any non-OK status is an error.
// Ends with `RESULT idle_p50_ms=... idle_p99_ms=... busy_p50_ms=... busy_p99_ms=...
// p99_ratio=... errors=...`.
//
// --compare_batching (issue 30, dynamic batching): instead of idle against busy, two busy
// phases, each on a fresh server over the same data while a training job runs: first
// --descriptor_max_batch=1 (every inference alone, one at a time: the path before batching),
// then the server's batching (--batched_flags, default "--descriptor_max_batch=8
// --descriptor_batch_delay_ms=2"); --rounds=N repeats the pair N times, alternating, and sums
// the rounds. Each phase scrapes don_descriptor_batch_size from the
// server's /metrics for the mean batch. --seed_data_dir=DIR serves the newest ready model of a
// copy of that server data directory's database and models (e.g. the demo's; its scenes are
// not copied and the directory is only read) instead of the bench's tiny model; the training
// job always runs on the bench's two small scenes. Ends with `RESULT clients=...
// unbatched_calls_per_s=... batched_calls_per_s=... ratio=... unbatched_p50_ms=...
// unbatched_p99_ms=... batched_p50_ms=... batched_p99_ms=... mean_batch=... errors=...
// meets_target=...` (target: ratio >= 2 with 0 errors and training running throughout).

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <mutex>
#include <random>
#include <sstream>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "grpcpp/grpcpp.h"
#include "proto/don/v1/descriptors.grpc.pb.h"
#include "proto/don/v1/jobs.grpc.pb.h"
#include "proto/don/v1/models.grpc.pb.h"
#include "proto/don/v1/training.grpc.pb.h"
#include "server/log.h"
#include "tests/server/metrics_scrape.h"
#include "tests/server/training_fixture.h"

namespace {
namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
using std::chrono::milliseconds;

struct Options {
  int clients = 16;
  double duration_s = 30;
  int image_width = 160;  // uploaded images are image_width x image_width * 3 / 4
  int torch_threads = 2;
  std::string server_flags;
  bool keep_data = false;
  bool compare_batching = false;
  int rounds = 1;  // --compare_batching: alternating pairs of phases
  std::string batched_flags = "--descriptor_max_batch=8 --descriptor_batch_delay_ms=2";
  std::string seed_data_dir;
};

[[noreturn]] void Die(const std::string& message) {
  std::fprintf(stderr, "server_load_bench: %s\n", message.c_str());
  std::exit(1);
}

Options ParseOptions(int argc, char** argv) {
  Options o;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    const size_t eq = arg.find('=');
    const std::string name = arg.substr(0, eq), value = eq == std::string::npos ? "" : arg.substr(eq + 1);
    auto number = [&](double low, double high) {
      char* end = nullptr;
      const double x = std::strtod(value.c_str(), &end);
      if (value.empty() || *end != '\0' || !(x >= low && x <= high)) {
        std::fprintf(stderr, "server_load_bench: %s must be a number in [%g, %g]\n", name.c_str(),
                     low, high);
        std::exit(2);
      }
      return x;
    };
    if (name == "--clients") {
      o.clients = static_cast<int>(number(1, 256));
    } else if (name == "--duration_s") {
      o.duration_s = number(1, 3600);
    } else if (name == "--image_width") {
      o.image_width = static_cast<int>(number(16, 1024));
    } else if (name == "--torch_threads") {
      o.torch_threads = static_cast<int>(number(1, 64));
    } else if (name == "--server_flags") {
      o.server_flags = value;
    } else if (name == "--keep_data") {
      o.keep_data = true;
    } else if (name == "--compare_batching") {
      o.compare_batching = true;
    } else if (name == "--rounds") {
      o.rounds = static_cast<int>(number(1, 100));
    } else if (name == "--batched_flags") {
      o.batched_flags = value;
    } else if (name == "--seed_data_dir") {
      o.seed_data_dir = value;
    } else {
      std::fprintf(stderr,
                   "server_load_bench: unknown flag %s\nusage: server_load_bench [--clients=16] "
                   "[--duration_s=30] [--image_width=160] [--torch_threads=2] "
                   "[--server_flags=\"...\"] [--keep_data] [--compare_batching [--rounds=1] "
                   "[--batched_flags=\"...\"] [--seed_data_dir=DIR]]\n",
                   arg.c_str());
      std::exit(2);
    }
  }
  return o;
}

// The uploads (image_width x image_width * 3 / 4; 160x120 by default) are larger than the
// server's default cap for the bench's 64x48 model (4 x 64 x 48 pixels), so the bench raises
// the cap to let them through; --server_flags can set it again.
std::string UploadCapFlag(int image_width) {
  const double pixels = static_cast<double>(image_width) * (image_width * 3 / 4);
  return "--max_image_pixels_factor=" +
         std::to_string(static_cast<int>(std::max(4.0, std::ceil(pixels / (64 * 48)))));
}

class ServerProcess {
 public:
  ServerProcess(const fs::path& root, const Options& o, const std::string& extra_flags = "")
      : root_(root) {
    const fs::path port_file = root / "port";
    const fs::path metrics_port_file = root / "metrics_port";
    fs::remove(port_file);
    fs::remove(metrics_port_file);
    pid_ = fork();
    if (pid_ == 0) {
      const int fd = open((root / "server.log").c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
      dup2(fd, STDERR_FILENO);
      std::vector<std::string> args = {DON_SERVER_PATH,
                                       "--data_dir=" + (root / "data").string(),
                                       "--address=127.0.0.1:0",
                                       "--camera_scale=0.25",
                                       "--shutdown_grace_s=1",
                                       "--torch_threads=" + std::to_string(o.torch_threads),
                                       "--port_file=" + port_file.string(),
                                       "--metrics_port_file=" + metrics_port_file.string(),
                                       UploadCapFlag(o.image_width)};
      std::istringstream extra(o.server_flags + " " + extra_flags);
      for (std::string flag; extra >> flag;) args.push_back(flag);
      std::vector<char*> argv;
      for (std::string& arg : args) argv.push_back(arg.data());
      argv.push_back(nullptr);
      execv(DON_SERVER_PATH, argv.data());
      _exit(127);
    }
    const auto deadline = Clock::now() + std::chrono::seconds(180);
    while (port_ == 0 && Clock::now() < deadline) {
      if (waitpid(pid_, nullptr, WNOHANG) == pid_) {
        pid_ = -1;
        Die("don_server exited at start; see " + (root / "server.log").string());
      }
      std::ifstream in(port_file);
      if (!(in >> port_)) port_ = 0;
      std::this_thread::sleep_for(milliseconds(20));
    }
    if (port_ == 0) Die("don_server did not start within 180 s");
    std::ifstream(metrics_port_file) >> metrics_port_;  // written before the port file
  }
  ~ServerProcess() {
    if (pid_ > 0) {
      kill(pid_, SIGTERM);
      waitpid(pid_, nullptr, 0);
    }
  }
  std::shared_ptr<grpc::Channel> NewChannel() const {
    grpc::ChannelArguments arguments;
    arguments.SetMaxReceiveMessageSize(64 << 20);
    // One connection per client, as separate client processes would have.
    arguments.SetInt(GRPC_ARG_USE_LOCAL_SUBCHANNEL_POOL, 1);
    return grpc::CreateCustomChannel("127.0.0.1:" + std::to_string(port_),
                                     grpc::InsecureChannelCredentials(), arguments);
  }
  int metrics_port() const { return metrics_port_; }

 private:
  fs::path root_;
  pid_t pid_ = -1;
  int port_ = 0;
  int metrics_port_ = 0;
};

std::unique_ptr<grpc::ClientContext> Call(double deadline_s = 30) {
  auto context = std::make_unique<grpc::ClientContext>();
  context->set_deadline(std::chrono::system_clock::now() +
                        milliseconds(static_cast<int64_t>(deadline_s * 1000)));
  return context;
}

don::v1::Job WaitForJob(don::v1::JobService::Stub& jobs, const std::string& name,
                        const std::function<bool(const don::v1::Job&)>& done, double timeout_s) {
  const auto deadline = Clock::now() + milliseconds(static_cast<int64_t>(timeout_s * 1000));
  don::v1::Job job;
  while (Clock::now() < deadline) {
    don::v1::GetJobRequest request;
    request.set_name(name);
    auto context = Call();
    const grpc::Status status = jobs.GetJob(context.get(), request, &job);
    if (!status.ok()) Die("GetJob " + name + ": " + status.error_message());
    if (done(job)) return job;
    std::this_thread::sleep_for(milliseconds(100));
  }
  Die("timed out waiting for " + name + ": " + job.DebugString());
}

don::v1::Image RandomImage(int width, int height, uint32_t seed) {
  std::mt19937 random(seed);
  std::string data(static_cast<size_t>(width) * height * 3, '\0');
  for (char& byte : data) byte = static_cast<char>(random() & 0xff);
  don::v1::Image image;
  image.set_width(width);
  image.set_height(height);
  image.set_encoding(don::v1::Image::ENCODING_RGB8);
  image.set_data(std::move(data));
  return image;
}

struct PhaseResult {
  std::vector<double> latencies_ms;  // every call, sorted
  std::map<std::string, std::vector<double>> by_rpc;
  int errors = 0;
  std::string first_error;
  double seconds = 0;
};

double Percentile(const std::vector<double>& sorted, double q) {
  if (sorted.empty()) return 0;
  const size_t rank = static_cast<size_t>(std::ceil(q * sorted.size()));
  return sorted[std::min(sorted.size() - 1, rank == 0 ? 0 : rank - 1)];
}

PhaseResult RunPhase(const ServerProcess& server, const Options& o, const std::string& model) {
  const int height = o.image_width * 3 / 4;
  PhaseResult result;
  std::mutex mutex;
  const auto start = Clock::now();
  const auto end = start + milliseconds(static_cast<int64_t>(o.duration_s * 1000));
  std::vector<std::thread> clients;
  for (int c = 0; c < o.clients; ++c) {
    clients.emplace_back([&, c] {
      auto stub = don::v1::DescriptorService::NewStub(server.NewChannel());
      don::v1::ComputeDescriptorsRequest compute;
      compute.set_model(model);
      *compute.mutable_image()->mutable_image() = RandomImage(o.image_width, height, 100 + c);
      don::v1::FindBestMatchRequest match;
      match.set_model(model);
      *match.mutable_reference_pixel()->mutable_image()->mutable_image() =
          compute.image().image();
      match.mutable_reference_pixel()->set_u(o.image_width / 2);
      match.mutable_reference_pixel()->set_v(height / 2);
      *match.add_targets()->mutable_image() = RandomImage(o.image_width, height, 500 + c);
      std::vector<double> compute_ms, match_ms;
      int errors = 0;
      std::string first_error;
      for (int i = 0; Clock::now() < end; ++i) {
        const bool is_compute = (i + c) % 2 == 0;
        auto context = Call();
        const auto t0 = Clock::now();
        grpc::Status status;
        if (is_compute) {
          don::v1::ComputeDescriptorsResponse response;
          status = stub->ComputeDescriptors(context.get(), compute, &response);
        } else {
          don::v1::FindBestMatchResponse response;
          status = stub->FindBestMatch(context.get(), match, &response);
        }
        const double ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
        if (!status.ok()) {
          if (errors++ == 0) first_error = status.error_message();
          continue;
        }
        (is_compute ? compute_ms : match_ms).push_back(ms);
      }
      std::lock_guard<std::mutex> lock(mutex);
      auto& all = result.latencies_ms;
      all.insert(all.end(), compute_ms.begin(), compute_ms.end());
      all.insert(all.end(), match_ms.begin(), match_ms.end());
      auto& rc = result.by_rpc["ComputeDescriptors"];
      rc.insert(rc.end(), compute_ms.begin(), compute_ms.end());
      auto& rm = result.by_rpc["FindBestMatch"];
      rm.insert(rm.end(), match_ms.begin(), match_ms.end());
      result.errors += errors;
      if (result.first_error.empty()) result.first_error = first_error;
    });
  }
  for (std::thread& client : clients) client.join();
  result.seconds = std::chrono::duration<double>(Clock::now() - start).count();
  std::sort(result.latencies_ms.begin(), result.latencies_ms.end());
  for (auto& [name, values] : result.by_rpc) std::sort(values.begin(), values.end());
  return result;
}

void Report(const char* phase, const PhaseResult& r) {
  std::printf("%-5s %6zu calls in %.1f s (%.1f/s), errors %d: p50 %.1f ms, p99 %.1f ms, max %.1f ms",
              phase, r.latencies_ms.size(), r.seconds, r.latencies_ms.size() / r.seconds,
              r.errors, Percentile(r.latencies_ms, 0.5), Percentile(r.latencies_ms, 0.99),
              r.latencies_ms.empty() ? 0.0 : r.latencies_ms.back());
  for (const auto& [name, values] : r.by_rpc) {
    std::printf("; %s p50 %.1f p99 %.1f", name.c_str(), Percentile(values, 0.5),
                Percentile(values, 0.99));
  }
  std::printf("\n");
  if (r.errors > 0) std::printf("      first error: %s\n", r.first_error.c_str());
  std::fflush(stdout);
}

// Submits a tiny training job of `steps` steps and waits until `done` holds for it.
don::v1::Job Train(const ServerProcess& server, const std::vector<std::string>& scenes, int steps,
                   const std::function<bool(const don::v1::Job&)>& done, double timeout_s) {
  auto channel = server.NewChannel();
  auto training = don::v1::TrainingService::NewStub(channel);
  auto jobs = don::v1::JobService::NewStub(channel);
  don::v1::Job job;
  auto context = Call();
  const grpc::Status status = training->SubmitTraining(
      context.get(), don::server::testing::TinyTraining(scenes, steps, steps), &job);
  if (!status.ok()) Die("SubmitTraining: " + status.error_message());
  return WaitForJob(*jobs, job.name(), done, timeout_s);
}

// Trains the tiny model the interactive calls use; returns its name.
std::string TrainTinyModel(const ServerProcess& server, const std::vector<std::string>& scenes) {
  std::printf("training the model for the interactive calls...\n");
  std::fflush(stdout);
  const don::v1::Job job = Train(server, scenes, 4,
      [](const don::v1::Job& j) { return j.state() >= don::v1::JOB_STATE_SUCCEEDED; }, 900);
  if (job.state() != don::v1::JOB_STATE_SUCCEEDED) Die("training failed: " + job.DebugString());
  return job.training().model();
}

void WarmUp(const ServerProcess& server, const Options& o, const std::string& model) {
  Options warm = o;
  warm.duration_s = 2;
  warm.clients = 2;
  RunPhase(server, warm, model);  // loads the model into the registry
}

// A training job that outlasts the window, running (at least one step done) on return.
don::v1::Job StartBusyTraining(const ServerProcess& server,
                               const std::vector<std::string>& scenes) {
  const don::v1::Job job = Train(server, scenes, 1000000,
                                 [](const don::v1::Job& j) {
                                   return j.state() > don::v1::JOB_STATE_RUNNING ||
                                          j.training().progress().step() >= 1;
                                 },
                                 600);
  if (job.state() != don::v1::JOB_STATE_RUNNING) {
    Die("the training job is not running: " + job.DebugString());
  }
  return job;
}

// What the training job did since `started` (StartBusyTraining's job); cancels it.
struct TrainingDuring {
  int steps = 0;
  bool still_running = false;
};
TrainingDuring StopBusyTraining(const ServerProcess& server, const don::v1::Job& started) {
  auto jobs = don::v1::JobService::NewStub(server.NewChannel());
  const don::v1::Job now =
      WaitForJob(*jobs, started.name(), [](const don::v1::Job&) { return true; }, 60);
  TrainingDuring during;
  during.still_running = now.state() == don::v1::JOB_STATE_RUNNING;
  during.steps = now.training().progress().step() - started.training().progress().step();
  auto context = Call();
  don::v1::CancelJobRequest cancel;
  cancel.set_name(started.name());
  don::v1::Job cancelled;
  jobs->CancelJob(context.get(), cancel, &cancelled);
  WaitForJob(*jobs, started.name(),
             [](const don::v1::Job& j) { return j.state() > don::v1::JOB_STATE_RUNNING; }, 120);
  return during;
}

// Idle against busy (issue 7).
int RunIdleAgainstBusy(const fs::path& root, const Options& o,
                       const std::vector<std::string>& scenes) {
  ServerProcess server(root, o);
  const std::string model = TrainTinyModel(server, scenes);
  WarmUp(server, o, model);
  std::printf("model %s; %d clients, %.0f s per phase, %dx%d uploaded images, torch_threads=%d\n",
              model.c_str(), o.clients, o.duration_s, o.image_width, o.image_width * 3 / 4,
              o.torch_threads);
  std::fflush(stdout);
  const PhaseResult idle = RunPhase(server, o, model);
  Report("idle", idle);
  const don::v1::Job busy_job = StartBusyTraining(server, scenes);
  const PhaseResult busy = RunPhase(server, o, model);
  const TrainingDuring during = StopBusyTraining(server, busy_job);
  Report("busy", busy);
  std::printf("      training during the busy phase: %d steps (%.2f steps/s), %s at its end\n",
              during.steps, during.steps / busy.seconds,
              during.still_running ? "still running" : "NOT running");
  const double idle_p99 = Percentile(idle.latencies_ms, 0.99);
  const double busy_p99 = Percentile(busy.latencies_ms, 0.99);
  const double ratio = idle_p99 > 0 ? busy_p99 / idle_p99 : 0;
  const int errors = idle.errors + busy.errors;
  std::printf("p99 busy/idle %.2f (target <= 2), errors %d (target 0)\n", ratio, errors);
  std::printf(
      "RESULT idle_p50_ms=%.2f idle_p99_ms=%.2f busy_p50_ms=%.2f busy_p99_ms=%.2f "
      "p99_ratio=%.3f errors=%d idle_calls=%zu busy_calls=%zu busy_training_steps=%d\n",
      Percentile(idle.latencies_ms, 0.5), idle_p99, Percentile(busy.latencies_ms, 0.5), busy_p99,
      ratio, errors, idle.latencies_ms.size(), busy.latencies_ms.size(), during.steps);
  return errors == 0 && during.still_running ? 0 : 1;
}

// --seed_data_dir: the seed's database and models (not its scenes) under `data_dir`, before
// the bench imports its scenes there. The seed is only read.
void CopySeed(const fs::path& seed, const fs::path& data_dir) {
  if (!fs::exists(seed / "don.db")) Die(seed.string() + " has no don.db (not a server data dir)");
  fs::create_directories(data_dir);
  for (const char* file : {"don.db", "don.db-wal", "don.db-shm"}) {
    if (fs::exists(seed / file)) fs::copy_file(seed / file, data_dir / file);
  }
  fs::copy(seed / "models", data_dir / "models", fs::copy_options::recursive);
}

// The newest ready model of the server's store.
std::string NewestReadyModel(const ServerProcess& server) {
  auto models = don::v1::ModelService::NewStub(server.NewChannel());
  don::v1::ListModelsRequest request;
  request.set_page_size(100);
  don::v1::ListModelsResponse response;
  auto context = Call();
  const grpc::Status status = models->ListModels(context.get(), request, &response);
  if (!status.ok()) Die("ListModels: " + status.error_message());
  for (const don::v1::Model& model : response.models()) {
    if (model.ready()) return model.name();
  }
  Die("the seed data dir has no ready model");
}

// Images and forward passes so far (don_descriptor_batch_size's sum and count).
std::pair<double, double> BatchTotals(const ServerProcess& server) {
  namespace t = don::server::testing;
  const std::vector<t::Sample> samples =
      t::ParseExposition(t::Body(t::HttpGet(server.metrics_port(), "/metrics")));
  return {t::Sum(samples, "don_descriptor_batch_size_sum"),
          t::Sum(samples, "don_descriptor_batch_size_count")};
}

struct BusyPhase {
  PhaseResult calls;
  TrainingDuring training;
  double mean_batch = 0;
};

BusyPhase RunBusyPhase(const fs::path& root, const Options& o,
                       const std::vector<std::string>& scenes, const std::string& flags,
                       std::string* model) {
  ServerProcess server(root, o, flags);
  if (model->empty()) *model = o.seed_data_dir.empty() ? TrainTinyModel(server, scenes)
                                                       : NewestReadyModel(server);
  WarmUp(server, o, *model);
  const don::v1::Job job = StartBusyTraining(server, scenes);
  BusyPhase phase;
  const auto before = BatchTotals(server);
  phase.calls = RunPhase(server, o, *model);
  const auto after = BatchTotals(server);
  const double passes = after.second - before.second;
  phase.mean_batch = passes > 0 ? (after.first - before.first) / passes : 0;
  phase.training = StopBusyTraining(server, job);
  return phase;
}

// Dynamic batching against one inference at a time (issue 30), both while training runs.
// Adds `round` to `total` (calls, seconds, errors, training steps and whether it ran
// throughout; the mean batch weighted by time). Start `total` with training.still_running true.
void Accumulate(const BusyPhase& round, BusyPhase* total) {
  PhaseResult& calls = total->calls;
  const double seconds = calls.seconds + round.calls.seconds;
  total->mean_batch =
      (total->mean_batch * calls.seconds + round.mean_batch * round.calls.seconds) / seconds;
  calls.latencies_ms.insert(calls.latencies_ms.end(), round.calls.latencies_ms.begin(),
                            round.calls.latencies_ms.end());
  std::sort(calls.latencies_ms.begin(), calls.latencies_ms.end());
  calls.errors += round.calls.errors;
  if (calls.first_error.empty()) calls.first_error = round.calls.first_error;
  calls.seconds = seconds;
  total->training.steps += round.training.steps;
  total->training.still_running = total->training.still_running && round.training.still_running;
}

int RunBatchingComparison(const fs::path& root, const Options& o,
                          const std::vector<std::string>& scenes) {
  std::string model;
  BusyPhase unbatched, batched;
  unbatched.training.still_running = batched.training.still_running = true;
  // Rounds alternate the two servers, so that load from outside the bench hits both alike.
  for (int round = 0; round < o.rounds; ++round) {
    const BusyPhase one = RunBusyPhase(root, o, scenes, "--descriptor_max_batch=1", &model);
    if (round == 0) {
      std::printf("model %s; %d clients, %.0f s per phase, %d round(s), %dx%d uploaded images, "
                  "torch_threads=%d\n",
                  model.c_str(), o.clients, o.duration_s, o.rounds, o.image_width,
                  o.image_width * 3 / 4, o.torch_threads);
    }
    Report("max_batch=1", one.calls);
    const BusyPhase many = RunBusyPhase(root, o, scenes, o.batched_flags, &model);
    Report("batched", many.calls);
    std::printf("      mean batch %.2f and %.2f; training steps %d and %d\n", one.mean_batch,
                many.mean_batch, one.training.steps, many.training.steps);
    std::fflush(stdout);
    Accumulate(one, &unbatched);
    Accumulate(many, &batched);
  }
  const auto rate = [](const BusyPhase& p) { return p.calls.latencies_ms.size() / p.calls.seconds; };
  const double ratio = rate(unbatched) > 0 ? rate(batched) / rate(unbatched) : 0;
  const int errors = unbatched.calls.errors + batched.calls.errors;
  const bool training = unbatched.training.still_running && batched.training.still_running;
  std::printf("batched (%s): mean batch %.2f; training %d steps in the max_batch=1 phase, %d in "
              "the batched one, %s\n",
              o.batched_flags.c_str(), batched.mean_batch, unbatched.training.steps,
              batched.training.steps, training ? "running throughout" : "NOT running throughout");
  const bool meets = ratio >= 2 && errors == 0 && training;
  std::printf(
      "RESULT clients=%d unbatched_calls_per_s=%.2f batched_calls_per_s=%.2f ratio=%.3f "
      "unbatched_p50_ms=%.1f unbatched_p99_ms=%.1f batched_p50_ms=%.1f batched_p99_ms=%.1f "
      "mean_batch=%.2f errors=%d training_steps=%d,%d meets_target=%d\n",
      o.clients, rate(unbatched), rate(batched), ratio,
      Percentile(unbatched.calls.latencies_ms, 0.5), Percentile(unbatched.calls.latencies_ms, 0.99),
      Percentile(batched.calls.latencies_ms, 0.5), Percentile(batched.calls.latencies_ms, 0.99),
      batched.mean_batch, errors, unbatched.training.steps, batched.training.steps, meets ? 1 : 0);
  return errors == 0 && training ? 0 : 1;
}

}  // namespace

int main(int argc, char** argv) {
  const Options o = ParseOptions(argc, argv);
  don::server::SetLoggingEnabled(false);
  const fs::path root = fs::temp_directory_path() / ("don_load_bench_" + std::to_string(getpid()));
  fs::remove_all(root);
  fs::create_directories(root);
  if (!o.seed_data_dir.empty()) {
    if (!o.compare_batching) Die("--seed_data_dir needs --compare_batching");
    CopySeed(o.seed_data_dir, root / "data");
  }
  const std::vector<std::string> scenes =
      don::server::testing::ImportProcessedScenes(root / "data", 2);
  if (scenes.size() != 2) Die("could not write the test scenes");
  const int rc = o.compare_batching ? RunBatchingComparison(root, o, scenes)
                                    : RunIdleAgainstBusy(root, o, scenes);
  if (!o.keep_data) fs::remove_all(root);
  return rc;
}
