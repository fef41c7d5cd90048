// What one oversize upload costs the server and the other clients (issue 30): small descriptor
// calls run against a model while one client sends a single FindBestMatch whose target is a
// large uploaded image (4096x4096 by default, 48 MB; FindBestMatch needs no token).
//
//   oversize_request_bench [--clients=2] [--baseline_s=5] [--window_s=10]
//                          [--oversize_width=4096] [--oversize_height=4096]
//                          [--resolution_input] [--server_flags="--flag=value ..."]
//                          [--keep_data]
//
// It starts don_server (the build's, tests/server/server_process.h) with a temporary data
// directory holding two small processed scenes (tests/server/training_fixture.h), trains a tiny
// model through the API (ResNet-18 at 64x48: the default pixel cap, 4 x 64 x 48 = 12288 pixels)
// and then runs two phases:
//   baseline  `clients` threads call ComputeDescriptors and FindBestMatch back to back on their
//             own 64x48 uploads for --baseline_s;
//   window    the same for --window_s, while, 1 s in, one more client sends the oversize
//             FindBestMatch (deadline 300 s; the window is extended until it has answered).
// A thread samples the server's VmRSS (/proc/PID/status) every 10 ms. Reported: the oversize
// call's status and latency, the server's RSS just before it and its peak in the window, and the
// small calls' p50/p99/max in both phases. The target: RSS rises by at most 200 MB and no
// small call in the window takes more than 1 s.
//
// To see what a request the cap lets through costs, raise the cap and send a large image under
// it, e.g. --server_flags=--max_image_pixels_factor=1024 --oversize_width=2048
// --oversize_height=1536 (1024 x 3072 pixels: exactly the cap); --resolution_input asks for
// RESOLUTION_INPUT, so that the network runs on the whole image instead of a model-size copy.
//
// Ends with one line `RESULT oversize_code=... oversize_ms=... rss_before_mb=... rss_peak_mb=...
// rss_rise_mb=... small_p50_ms=... small_p99_ms=... small_max_ms=... baseline_max_ms=...
// small_calls=... errors=... meets_target=0|1`.

#include <sys/types.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <random>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/str_split.h"
#include "grpcpp/grpcpp.h"
#include "proto/don/v1/descriptors.grpc.pb.h"
#include "proto/don/v1/training.grpc.pb.h"
#include "server/log.h"
#include "tests/server/server_process.h"
#include "tests/server/training_fixture.h"

namespace {
namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
using std::chrono::milliseconds;

struct Options {
  int clients = 2;
  double baseline_s = 5;
  double window_s = 10;
  int oversize_width = 4096;
  int oversize_height = 4096;
  bool resolution_input = false;
  std::string server_flags;
  bool keep_data = false;
};

[[noreturn]] void Die(const std::string& message) {
  std::fprintf(stderr, "oversize_request_bench: %s\n", message.c_str());
  std::exit(1);
}

Options ParseOptions(int argc, char** argv) {
  Options o;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    const size_t eq = arg.find('=');
    const std::string name = arg.substr(0, eq);
    const std::string value = eq == std::string::npos ? "" : arg.substr(eq + 1);
    auto number = [&](double low, double high) {
      char* end = nullptr;
      const double x = std::strtod(value.c_str(), &end);
      if (value.empty() || *end != '\0' || !(x >= low && x <= high)) {
        std::fprintf(stderr, "oversize_request_bench: %s=%s: give a number in [%g, %g]\n",
                     name.c_str(), value.c_str(), low, high);
        std::exit(2);
      }
      return x;
    };
    if (name == "--clients") {
      o.clients = static_cast<int>(number(1, 64));
    } else if (name == "--baseline_s") {
      o.baseline_s = number(1, 600);
    } else if (name == "--window_s") {
      o.window_s = number(2, 600);
    } else if (name == "--oversize_width") {
      o.oversize_width = static_cast<int>(number(16, 4096));
    } else if (name == "--oversize_height") {
      o.oversize_height = static_cast<int>(number(16, 4096));
    } else if (name == "--resolution_input") {
      o.resolution_input = true;
    } else if (name == "--server_flags") {
      o.server_flags = value;
    } else if (name == "--keep_data") {
      o.keep_data = true;
    } else {
      std::fprintf(stderr,
                   "oversize_request_bench: unknown flag %s\nusage: oversize_request_bench "
                   "[--clients=2] [--baseline_s=5] [--window_s=10] [--oversize_width=4096] "
                   "[--oversize_height=4096] [--resolution_input] [--server_flags=\"...\"] "
                   "[--keep_data]\n",
                   arg.c_str());
      std::exit(2);
    }
  }
  return o;
}

std::shared_ptr<grpc::Channel> NewChannel(int port) {
  grpc::ChannelArguments arguments;
  arguments.SetMaxReceiveMessageSize(64 << 20);
  arguments.SetMaxSendMessageSize(64 << 20);
  arguments.SetInt(GRPC_ARG_USE_LOCAL_SUBCHANNEL_POOL, 1);  // a connection of its own
  return grpc::CreateCustomChannel("127.0.0.1:" + std::to_string(port),
                                   grpc::InsecureChannelCredentials(), arguments);
}

std::unique_ptr<grpc::ClientContext> Call(double deadline_s) {
  auto context = std::make_unique<grpc::ClientContext>();
  context->set_deadline(std::chrono::system_clock::now() +
                        milliseconds(static_cast<int64_t>(deadline_s * 1000)));
  return context;
}

don::v1::Image RandomImage(int width, int height, uint32_t seed) {
  std::mt19937 random(seed);
  std::string data(static_cast<size_t>(width) * height * 3, '\0');
  for (size_t i = 0; i + 4 <= data.size(); i += 4) {
    const uint32_t word = random();
    std::memcpy(&data[i], &word, 4);
  }
  don::v1::Image image;
  image.set_width(width);
  image.set_height(height);
  image.set_encoding(don::v1::Image::ENCODING_RGB8);
  image.set_data(std::move(data));
  return image;
}

// VmRSS of `pid` in MB; 0 if unreadable.
double RssMb(pid_t pid) {
  std::ifstream status("/proc/" + std::to_string(pid) + "/status");
  for (std::string line; std::getline(status, line);) {
    if (line.rfind("VmRSS:", 0) == 0) return std::atof(line.c_str() + 6) / 1024.0;
  }
  return 0;
}

double Percentile(std::vector<double> values, double q) {
  if (values.empty()) return 0;
  std::sort(values.begin(), values.end());
  const size_t rank = static_cast<size_t>(std::ceil(q * values.size()));
  return values[std::min(values.size() - 1, rank == 0 ? 0 : rank - 1)];
}

// The small clients: back-to-back ComputeDescriptors and FindBestMatch on 64x48 uploads until
// `stop`; every latency in ms into `latencies`, non-OK calls counted in `errors`.
class SmallClients {
 public:
  SmallClients(int port, const std::string& model, int clients) {
    for (int c = 0; c < clients; ++c) {
      threads_.emplace_back([this, port, model, c] { Run(port, model, c); });
    }
  }
  ~SmallClients() { Stop(); }
  void Stop() {
    stop_ = true;
    for (std::thread& thread : threads_) {
      if (thread.joinable()) thread.join();
    }
  }
  std::vector<double> latencies() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return latencies_;
  }
  int errors() const { return errors_; }
  std::string first_error() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return first_error_;
  }

 private:
  void Run(int port, const std::string& model, int c) {
    auto stub = don::v1::DescriptorService::NewStub(NewChannel(port));
    don::v1::ComputeDescriptorsRequest compute;
    compute.set_model(model);
    *compute.mutable_image()->mutable_image() = RandomImage(64, 48, 100 + c);
    don::v1::FindBestMatchRequest match;
    match.set_model(model);
    *match.mutable_reference_pixel()->mutable_image() = compute.image();
    match.mutable_reference_pixel()->set_u(32);
    match.mutable_reference_pixel()->set_v(24);
    *match.add_targets()->mutable_image() = RandomImage(64, 48, 500 + c);
    for (int i = 0; !stop_; ++i) {
      auto context = Call(60);
      const auto t0 = Clock::now();
      grpc::Status status;
      if ((i + c) % 2 == 0) {
        don::v1::ComputeDescriptorsResponse response;
        status = stub->ComputeDescriptors(context.get(), compute, &response);
      } else {
        don::v1::FindBestMatchResponse response;
        status = stub->FindBestMatch(context.get(), match, &response);
      }
      const double ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
      std::lock_guard<std::mutex> lock(mutex_);
      if (!status.ok()) {
        if (errors_++ == 0) first_error_ = status.error_message();
        continue;
      }
      latencies_.push_back(ms);
    }
  }

  std::atomic<bool> stop_{false};
  std::vector<std::thread> threads_;
  mutable std::mutex mutex_;
  std::vector<double> latencies_;
  std::atomic<int> errors_{0};
  std::string first_error_;
};

// Samples the server's RSS every 10 ms; the peak since the last Reset().
class RssSampler {
 public:
  explicit RssSampler(pid_t pid) : pid_(pid), thread_([this] { Run(); }) {}
  ~RssSampler() {
    stop_ = true;
    thread_.join();
  }
  void Reset() {
    std::lock_guard<std::mutex> lock(mutex_);
    peak_mb_ = RssMb(pid_);
  }
  double peak_mb() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return peak_mb_;
  }

 private:
  void Run() {
    while (!stop_) {
      const double mb = RssMb(pid_);
      {
        std::lock_guard<std::mutex> lock(mutex_);
        peak_mb_ = std::max(peak_mb_, mb);
      }
      std::this_thread::sleep_for(milliseconds(10));
    }
  }
  const pid_t pid_;
  mutable std::mutex mutex_;
  double peak_mb_ = 0;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

void ReportSmall(const char* phase, const std::vector<double>& ms, double seconds) {
  std::printf("%-8s %5zu small calls in %.1f s (%.1f/s): p50 %.1f ms, p99 %.1f ms, max %.1f ms\n",
              phase, ms.size(), seconds, ms.size() / seconds, Percentile(ms, 0.5),
              Percentile(ms, 0.99), Percentile(ms, 1.0));
  std::fflush(stdout);
}

}  // namespace

int main(int argc, char** argv) {
  const Options o = ParseOptions(argc, argv);
  don::server::SetLoggingEnabled(false);
  const fs::path root =
      fs::temp_directory_path() / ("don_oversize_bench_" + std::to_string(getpid()));
  fs::remove_all(root);
  fs::create_directories(root);
  const std::vector<std::string> scenes =
      don::server::testing::ImportProcessedScenes(root / "data", 2);
  if (scenes.size() != 2) Die("could not write the test scenes");
  std::vector<std::string> flags = {"--torch_threads=2"};
  for (const auto& flag : absl::StrSplit(o.server_flags, ' ', absl::SkipEmpty())) {
    flags.emplace_back(flag);
  }
  int rc = 0;
  {
    don::server::testing::ServerProcess server(root / "data", root / "server.log", flags);
    if (server.port() == 0) Die("don_server did not start; see " + (root / "server.log").string());
    auto channel = NewChannel(server.port());
    auto training = don::v1::TrainingService::NewStub(channel);

    std::printf("training the model for the descriptor calls...\n");
    std::fflush(stdout);
    don::v1::Job job;
    {
      auto context = Call(60);
      const grpc::Status status = training->SubmitTraining(
          context.get(), don::server::testing::TinyTraining(scenes, 4), &job);
      if (!status.ok()) Die("SubmitTraining: " + status.error_message());
    }
    for (int i = 0; i < 9000 && job.state() < don::v1::JOB_STATE_SUCCEEDED; ++i) {
      std::this_thread::sleep_for(milliseconds(100));
      don::v1::GetTrainingRequest get;
      get.set_name(job.name());
      auto context = Call(30);
      if (!training->GetTraining(context.get(), get, &job).ok()) Die("GetTraining failed");
    }
    if (job.state() != don::v1::JOB_STATE_SUCCEEDED) Die("training failed: " + job.DebugString());
    const std::string model = job.training().model();
    {  // Warm-up: loads the model.
      SmallClients warm(server.port(), model, 1);
      std::this_thread::sleep_for(milliseconds(1000));
    }
    std::printf("model %s (64x48); %d small clients on 64x48 uploads; oversize: one "
                "FindBestMatch with a %dx%d target (%.1f MB)%s\n",
                model.c_str(), o.clients, o.oversize_width, o.oversize_height,
                o.oversize_width * static_cast<double>(o.oversize_height) * 3 / 1e6,
                o.resolution_input ? " at RESOLUTION_INPUT" : "");
    std::fflush(stdout);

    RssSampler rss(server.pid());
    const auto baseline_start = Clock::now();
    std::vector<double> baseline;
    int errors = 0;
    {
      SmallClients small(server.port(), model, o.clients);
      std::this_thread::sleep_for(milliseconds(static_cast<int64_t>(o.baseline_s * 1000)));
      small.Stop();
      baseline = small.latencies();
      errors += small.errors();
      if (small.errors() > 0) std::printf("first error: %s\n", small.first_error().c_str());
    }
    ReportSmall("baseline", baseline,
                std::chrono::duration<double>(Clock::now() - baseline_start).count());

    // The oversize request, built before the window so that building it costs the server
    // nothing.
    don::v1::FindBestMatchRequest oversize;
    oversize.set_model(model);
    *oversize.mutable_reference_pixel()->mutable_image()->mutable_image() =
        RandomImage(64, 48, 7);
    oversize.mutable_reference_pixel()->set_u(32);
    oversize.mutable_reference_pixel()->set_v(24);
    *oversize.add_targets()->mutable_image() =
        RandomImage(o.oversize_width, o.oversize_height, 9);
    if (o.resolution_input) oversize.set_resolution(don::v1::RESOLUTION_INPUT);
    auto oversize_stub = don::v1::DescriptorService::NewStub(NewChannel(server.port()));

    const auto window_start = Clock::now();
    std::vector<double> window;
    grpc::Status oversize_status;
    double oversize_ms = 0, rss_before_mb = 0;
    {
      SmallClients small(server.port(), model, o.clients);
      std::this_thread::sleep_for(milliseconds(1000));
      rss.Reset();
      rss_before_mb = rss.peak_mb();
      auto context = Call(300);
      const auto t0 = Clock::now();
      don::v1::FindBestMatchResponse response;
      oversize_status = oversize_stub->FindBestMatch(context.get(), oversize, &response);
      oversize_ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
      const auto window_end = std::max(
          window_start + milliseconds(static_cast<int64_t>(o.window_s * 1000)),
          Clock::now() + milliseconds(1000));
      std::this_thread::sleep_until(window_end);
      small.Stop();
      window = small.latencies();
      errors += small.errors();
      if (small.errors() > 0) std::printf("first error: %s\n", small.first_error().c_str());
    }
    const double rss_peak_mb = rss.peak_mb();
    ReportSmall("window", window,
                std::chrono::duration<double>(Clock::now() - window_start).count());
    const std::string code = oversize_status.ok() ? "OK" : [&] {
      static const char* kNames[] = {"OK", "CANCELLED", "UNKNOWN", "INVALID_ARGUMENT",
                                     "DEADLINE_EXCEEDED", "NOT_FOUND", "ALREADY_EXISTS",
                                     "PERMISSION_DENIED", "RESOURCE_EXHAUSTED",
                                     "FAILED_PRECONDITION", "ABORTED", "OUT_OF_RANGE",
                                     "UNIMPLEMENTED", "INTERNAL", "UNAVAILABLE", "DATA_LOSS",
                                     "UNAUTHENTICATED"};
      const int value = oversize_status.error_code();
      return std::string(value >= 0 && value <= 16 ? kNames[value] : "UNKNOWN_CODE");
    }();
    std::printf("oversize FindBestMatch: %s in %.1f ms%s%s\n", code.c_str(), oversize_ms,
                oversize_status.ok() ? "" : ": ", oversize_status.error_message().c_str());
    const double rise_mb = rss_peak_mb - rss_before_mb;
    const double small_max_ms = Percentile(window, 1.0);
    std::printf("server RSS: %.0f MB before, %.0f MB peak (+%.0f MB; target <= 200); small calls' "
                "worst %.0f ms (target <= 1000), baseline worst %.0f ms\n",
                rss_before_mb, rss_peak_mb, rise_mb, small_max_ms, Percentile(baseline, 1.0));
    const bool meets = rise_mb <= 200 && small_max_ms <= 1000 && errors == 0;
    std::printf(
        "RESULT oversize_code=%s oversize_ms=%.1f rss_before_mb=%.1f rss_peak_mb=%.1f "
        "rss_rise_mb=%.1f small_p50_ms=%.1f small_p99_ms=%.1f small_max_ms=%.1f "
        "baseline_max_ms=%.1f small_calls=%zu errors=%d meets_target=%d\n",
        code.c_str(), oversize_ms, rss_before_mb, rss_peak_mb, rise_mb, Percentile(window, 0.5),
        Percentile(window, 0.99), small_max_ms, Percentile(baseline, 1.0), window.size(), errors,
        meets ? 1 : 0);
    rc = meets ? 0 : 1;
  }
  if (!o.keep_data) fs::remove_all(root);
  return rc;
}
