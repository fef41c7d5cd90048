// Two don_server processes on one PostgreSQL job queue, one SIGKILLed mid-run (issue 31, done
// when 1). On loopback:
//   1. a real PostgreSQL server (initdb + pg_ctl in a temp dir, as `postgres` when root;
//      tests/server/postgres_process.h) and two don_server processes with
//      --job_store=postgresql://... sharing one data directory (server ids a and b);
//   2. server a collects one tiny scene per client (robot jobs: they run on a, its robot);
//   3. four clients (one channel to each server each; client c starts on server c % 2 and
//      fails over to the other on UNAVAILABLE) submit JOBS ProcessScene jobs (force: the whole
//      pipeline, TSDF fusion at VOXEL_MM to masks, on a 160x120 scene of a SCAN_S scan) with
//      request ids, one job at a time
//      per client (two jobs on one scene would write the same files), and wait for each;
//   4. once half the jobs ended and server a runs one, a is SIGKILLed, and restarted
//      RESTART_S later; server b re-claims a's job when its lease (LEASE_S) expires;
//   5. every job must end SUCCEEDED exactly once: `lost` counts jobs that did not succeed,
//      `finished_twice` jobs with more than one job_finished SUCCEEDED line in the servers'
//      logs (a job's completion is logged only after its owner's compare-and-set).
//
//   build/shared_queue_bench [--jobs=200] [--clients=4] [--lease_s=5] [--restart_s=2]
//                            [--scan_s=0.3] [--voxel_mm=6] [--keep]
//
// Ends with one line:
//   RESULT servers=2 clients=4 jobs=200 succeeded=200 lost=0 finished_twice=0 reclaimed=1
//     killed_running=1 reclaim_s=5.4 lease_s=5 job_median_s=.. jobs_per_s=.. wall_s=..
// (reclaim_s: from the SIGKILL to the re-claim of the killed server's running job(s), the
// slowest; reclaimed: jobs claimed more than once.)

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <mutex>
#include <regex>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "grpcpp/grpcpp.h"
#include "proto/don/v1/jobs.grpc.pb.h"
#include "proto/don/v1/scenes.grpc.pb.h"
#include "server/job_queue.h"  // NowNs
#include "server/job_store.h"
#include "server/log.h"
#include "server/postgres_job_store.h"
#include "tests/server/postgres_process.h"

namespace {
namespace fs = std::filesystem;
namespace v1 = don::v1;
using Clock = std::chrono::steady_clock;

double Seconds(Clock::time_point since) {
  return std::chrono::duration<double>(Clock::now() - since).count();
}

struct Flags {
  int jobs = 200;
  int clients = 4;
  double lease_s = 5;
  double restart_s = 2;
  double scan_s = 0.3;
  double voxel_mm = 6;
  bool keep = false;
};

// One don_server process: its own port file and log, the shared data directory and queue.
class Server {
 public:
  Server(const std::string& id, const fs::path& work, const fs::path& data_dir,
         const std::string& uri, double lease_s)
      : id_(id), work_(work), data_dir_(data_dir), uri_(uri), lease_s_(lease_s) {}
  ~Server() {
    if (pid_ > 0) Kill();
  }

  bool Start() {
    const std::string port_file = (work_ / (id_ + ".port")).string();
    fs::remove(port_file);
    const std::string log = (work_ / (id_ + "." + std::to_string(++starts_) + ".log")).string();
    logs_.push_back(log);
    std::vector<std::string> args = {DON_SERVER_PATH,
                                     "--data_dir=" + data_dir_.string(),
                                     "--address=127.0.0.1:" + std::to_string(port_),
                                     "--camera_scale=0.25",
                                     "--shutdown_grace_s=0",
                                     "--torch_threads=1",
                                     "--port_file=" + port_file,
                                     "--job_store=" + uri_,
                                     "--server_id=" + id_,
                                     "--job_lease_s=" + std::to_string(lease_s_)};
    pid_ = fork();
    if (pid_ == 0) {
      const int fd = open(log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
      dup2(fd, STDERR_FILENO);
      std::vector<char*> argv;
      for (std::string& arg : args) argv.push_back(arg.data());
      argv.push_back(nullptr);
      execv(DON_SERVER_PATH, argv.data());
      _exit(127);
    }
    const auto deadline = Clock::now() + std::chrono::seconds(180);
    while (Clock::now() < deadline) {
      std::ifstream in(port_file);
      int port = 0;
      if (in >> port && port != 0) {
        port_ = port;  // a restart listens on the same port (clients reconnect)
        return true;
      }
      int status = 0;
      if (waitpid(pid_, &status, WNOHANG) == pid_) {
        pid_ = -1;
        return false;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return false;
  }
  void Kill() {
    kill(pid_, SIGKILL);
    waitpid(pid_, nullptr, 0);
    pid_ = -1;
  }
  void Terminate() {
    kill(pid_, SIGTERM);
    waitpid(pid_, nullptr, 0);
    pid_ = -1;
  }
  std::string address() const { return "127.0.0.1:" + std::to_string(port_); }
  const std::vector<std::string>& logs() const { return logs_; }

 private:
  std::string id_;
  fs::path work_, data_dir_;
  std::string uri_;
  double lease_s_;
  pid_t pid_ = -1;
  int port_ = 0;
  int starts_ = 0;
  std::vector<std::string> logs_;
};

// A client with a channel to each server; calls go to the current one and fail over on
// UNAVAILABLE (what a gRPC client with both addresses and round_robin does).
class Client {
 public:
  Client(const std::vector<std::string>& addresses, int first) : current_(first) {
    for (const std::string& address : addresses) {
      auto channel = grpc::CreateChannel(address, grpc::InsecureChannelCredentials());
      scenes_.push_back(v1::SceneService::NewStub(channel));
      jobs_.push_back(v1::JobService::NewStub(channel));
    }
  }

  template <typename Call>
  grpc::Status WithFailover(Call call) {
    grpc::Status status;
    for (int attempt = 0; attempt < 200; ++attempt) {
      grpc::ClientContext context;
      context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
      status = call(&context, current_);
      if (status.error_code() != grpc::StatusCode::UNAVAILABLE &&
          status.error_code() != grpc::StatusCode::DEADLINE_EXCEEDED) {
        return status;
      }
      ++failovers_;
      current_ = (current_ + 1) % static_cast<int>(jobs_.size());
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    return status;
  }

  v1::SceneService::Stub& scenes(int i) { return *scenes_[i]; }
  v1::JobService::Stub& jobs(int i) { return *jobs_[i]; }
  int failovers() const { return failovers_; }

  // Polls until the job ends (or `timeout_s`).
  v1::Job Wait(const std::string& name, double timeout_s) {
    const auto start = Clock::now();
    v1::Job job;
    while (Seconds(start) < timeout_s) {
      v1::GetJobRequest request;
      request.set_name(name);
      grpc::Status status = WithFailover([&](grpc::ClientContext* context, int i) {
        return jobs(i).GetJob(context, request, &job);
      });
      if (status.ok() && job.state() != v1::JOB_STATE_QUEUED &&
          job.state() != v1::JOB_STATE_RUNNING) {
        return job;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    return job;
  }

 private:
  std::vector<std::unique_ptr<v1::SceneService::Stub>> scenes_;
  std::vector<std::unique_ptr<v1::JobService::Stub>> jobs_;
  int current_;
  int failovers_ = 0;
};

bool ParseFlags(int argc, char** argv, Flags* flags) {
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    auto value = [&](const char* name) -> const char* {
      const std::string prefix = std::string("--") + name + "=";
      return arg.rfind(prefix, 0) == 0 ? argv[i] + prefix.size() : nullptr;
    };
    if (const char* v = value("jobs")) {
      flags->jobs = std::atoi(v);
    } else if (const char* v = value("clients")) {
      flags->clients = std::atoi(v);
    } else if (const char* v = value("lease_s")) {
      flags->lease_s = std::atof(v);
    } else if (const char* v = value("restart_s")) {
      flags->restart_s = std::atof(v);
    } else if (const char* v = value("scan_s")) {
      flags->scan_s = std::atof(v);
    } else if (const char* v = value("voxel_mm")) {
      flags->voxel_mm = std::atof(v);
    } else if (arg == "--keep") {
      flags->keep = true;
    } else {
      std::fprintf(stderr, "unknown flag %s\n", arg.c_str());
      return false;
    }
  }
  return flags->jobs >= 2 && flags->clients >= 1 && flags->lease_s >= 1;
}

// job id -> number of job_finished state=SUCCEEDED lines in `logs`.
std::map<std::string, int> FinishedSucceeded(const std::vector<std::string>& logs) {
  std::map<std::string, int> finished;
  const std::regex job(R"( job=jobs/([a-z0-9_-]+))");
  for (const std::string& path : logs) {
    std::ifstream in(path);
    std::string line;
    while (std::getline(in, line)) {
      if (line.find("event=job_finished") == std::string::npos ||
          line.find("state=SUCCEEDED") == std::string::npos) {
        continue;
      }
      std::smatch match;
      if (std::regex_search(line, match, job)) ++finished[match[1]];
    }
  }
  return finished;
}

int Fail(const std::string& message) {
  std::fprintf(stderr, "shared_queue_bench: %s\n", message.c_str());
  std::printf("RESULT error=\"%s\"\n", message.c_str());
  return 1;
}

}  // namespace

int main(int argc, char** argv) {
  Flags flags;
  if (!ParseFlags(argc, argv, &flags)) {
    std::fprintf(stderr,
                 "usage: shared_queue_bench [--jobs=N] [--clients=N] [--lease_s=S] "
                 "[--restart_s=S] [--scan_s=S] [--voxel_mm=MM] [--keep]\n");
    return 2;
  }
  std::setvbuf(stdout, nullptr, _IOLBF, 0);  // progress lines as they happen, also to a file
  don::server::SetLoggingEnabled(false);
  const auto bench_start = Clock::now();
  don::server::testing::PostgresProcess postgres;
  if (!postgres.ok()) return Fail(postgres.error());
  if (!postgres.CreateDatabase("don")) return Fail("createdb don failed");
  const std::string uri = postgres.Uri("don");
  const fs::path work = fs::temp_directory_path() / ("don_shared_queue_" + std::to_string(getpid()));
  fs::remove_all(work);
  fs::create_directories(work / "data");
  std::printf("postgres %s, work dir %s\n", uri.c_str(), work.c_str());

  Server a("a", work, work / "data", uri, flags.lease_s);
  Server b("b", work, work / "data", uri, flags.lease_s);
  if (!a.Start() || !b.Start()) return Fail("a don_server did not start (logs in " + work.string() + ")");
  const std::vector<std::string> addresses = {a.address(), b.address()};
  std::printf("servers a %s, b %s (one data dir, one queue)\n", addresses[0].c_str(),
              addresses[1].c_str());

  // The queue as the bench sees it (owners, claims): a third connection to the database.
  don::server::PostgresJobStoreOptions store_options;
  store_options.uri = uri;
  auto store = don::server::PostgresJobStore::Create(store_options);
  if (!store.ok()) return Fail(store.status().ToString());

  // One tiny scene per client, collected by server a's robot.
  std::vector<std::string> scenes;
  {
    Client setup(addresses, 0);
    v1::CollectScenesRequest collect;
    collect.add_objects("mug");
    collect.set_scene_count(flags.clients);
    collect.set_scan_duration_s(flags.scan_s);
    collect.set_seed(7);
    v1::Job job;
    grpc::ClientContext context;
    grpc::Status status = setup.scenes(0).CollectScenes(&context, collect, &job);
    if (!status.ok()) return Fail("CollectScenes: " + status.error_message());
    job = setup.Wait(job.name(), 600);
    if (job.state() != v1::JOB_STATE_SUCCEEDED) return Fail("collect: " + job.DebugString());
    for (const std::string& scene : job.collect_scenes().scenes()) scenes.push_back(scene);
    if (static_cast<int>(scenes.size()) != flags.clients) return Fail("collected too few scenes");
  }
  std::printf("collected %zu scenes on a (%.1f s)\n", scenes.size(), Seconds(bench_start));

  // The clients.
  std::atomic<int> ended{0};
  std::mutex mutex;
  std::vector<double> job_seconds;
  std::map<std::string, v1::Job> final_jobs;  // request id -> last state seen
  int failovers = 0;
  const auto run_start = Clock::now();
  std::vector<std::thread> clients;
  for (int c = 0; c < flags.clients; ++c) {
    const int count = flags.jobs / flags.clients + (c < flags.jobs % flags.clients ? 1 : 0);
    clients.emplace_back([&, c, count] {
      Client client(addresses, c % 2);
      for (int i = 0; i < count; ++i) {
        v1::ProcessSceneRequest request;
        request.set_request_id("bench-" + std::to_string(c) + "-" + std::to_string(i));
        request.set_scene(scenes[c]);
        request.set_force(true);
        request.set_voxel_size_mm(flags.voxel_mm);
        const auto start = Clock::now();
        v1::Job job;
        grpc::Status status = client.WithFailover([&](grpc::ClientContext* context, int s) {
          return client.scenes(s).ProcessScene(context, request, &job);
        });
        if (status.ok()) job = client.Wait(job.name(), 600);
        std::lock_guard<std::mutex> lock(mutex);
        job_seconds.push_back(Seconds(start));
        final_jobs[request.request_id()] = job;
        ++ended;
      }
      std::lock_guard<std::mutex> lock(mutex);
      failovers += client.failovers();
    });
  }

  // Mid-run: once half the jobs ended and a runs one, kill a.
  std::vector<don::server::JobRecord> orphans;
  Clock::time_point killed_at;
  while (ended < flags.jobs / 2) std::this_thread::sleep_for(std::chrono::milliseconds(20));
  for (int tries = 0; tries < 2000 && orphans.empty(); ++tries) {
    auto running = (*store)->WithState(don::server::JobState::kRunning);
    if (running.ok()) {
      for (const auto& job : *running) {
        if (job.owner.rfind("a/", 0) == 0) orphans.push_back(job);
      }
    }
    if (orphans.empty()) std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  a.Kill();
  killed_at = Clock::now();
  const int64_t killed_ns = don::server::NowNs();
  // What a held when it died (a claim may have landed between the query and the kill).
  orphans.clear();
  auto running_at_kill = (*store)->WithState(don::server::JobState::kRunning);
  if (!running_at_kill.ok()) return Fail(running_at_kill.status().ToString());
  for (const auto& job : *running_at_kill) {
    if (job.owner.rfind("a/", 0) == 0) orphans.push_back(job);
  }
  std::printf("SIGKILLed a after %d jobs ended, holding %zu running job(s)\n", ended.load(),
              orphans.size());

  // a restarts RESTART_S after the kill (its start takes seconds: LibTorch); meanwhile the
  // re-claims are watched. A re-claim's time is its new claim's start_time (the claiming
  // server's clock, this host) minus the kill's.
  std::atomic<bool> restarted_ok{true};
  std::thread restarter([&] {
    std::this_thread::sleep_for(std::chrono::duration<double>(flags.restart_s));
    const auto start = Clock::now();
    restarted_ok = a.Start();
    std::printf("restarted a %.1f s after the kill (its start took %.1f s)\n", Seconds(killed_at),
                Seconds(start));
  });
  double reclaim_s = 0;
  std::set<std::string> pending;
  for (const auto& job : orphans) pending.insert(job.id);
  while (!pending.empty() && Seconds(killed_at) < 300) {
    for (auto it = pending.begin(); it != pending.end();) {
      auto job = (*store)->Get(*it);
      const auto old = std::find_if(orphans.begin(), orphans.end(),
                                    [&](const auto& o) { return o.id == *it; });
      // Claimed again (by b, or by a's next process), or it ended.
      if (job.ok() && (job->owner != old->owner || job->claims > old->claims ||
                       don::server::IsTerminal(job->state))) {
        const double after_s = (job->start_time_ns - killed_ns) / 1e9;
        reclaim_s = std::max(reclaim_s, after_s);
        std::printf("job %s re-claimed by %s %.2f s after the kill (claims %d)\n", it->c_str(),
                    job->owner.c_str(), after_s, job->claims);
        it = pending.erase(it);
      } else {
        ++it;
      }
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  restarter.join();
  if (!restarted_ok) return Fail("server a did not restart");
  for (std::thread& client : clients) client.join();
  const double run_s = Seconds(run_start);

  // The account.
  int succeeded = 0, lost = 0;
  std::set<std::string> ids;
  for (const auto& [request_id, job] : final_jobs) {
    if (job.state() == v1::JOB_STATE_SUCCEEDED) {
      ++succeeded;
    } else {
      ++lost;
      std::printf("not succeeded: %s %s\n", request_id.c_str(), job.ShortDebugString().c_str());
    }
    ids.insert(job.name().substr(std::string("jobs/").size()));
  }
  lost += flags.jobs - static_cast<int>(final_jobs.size());
  int reclaimed = 0, stored = 0;
  for (const std::string& id : ids) {
    auto job = (*store)->Get(id);
    if (!job.ok()) continue;
    ++stored;
    if (job->claims > 1) ++reclaimed;
  }
  std::vector<std::string> logs = a.logs();
  for (const std::string& log : b.logs()) logs.push_back(log);
  const std::map<std::string, int> finished = FinishedSucceeded(logs);
  int finished_twice = 0, finished_never = 0;
  for (const std::string& id : ids) {
    auto it = finished.find(id);
    if (it == finished.end()) {
      ++finished_never;
    } else if (it->second > 1) {
      ++finished_twice;
      std::printf("finished twice: %s (%d)\n", id.c_str(), it->second);
    }
  }
  std::sort(job_seconds.begin(), job_seconds.end());
  const double median = job_seconds.empty() ? 0 : job_seconds[job_seconds.size() / 2];
  a.Terminate();
  b.Terminate();
  if (!flags.keep) fs::remove_all(work);
  std::printf(
      "RESULT servers=2 clients=%d jobs=%d succeeded=%d lost=%d finished_twice=%d "
      "finished_unlogged=%d distinct_ids=%zu reclaimed=%d killed_running=%zu reclaim_s=%.2f "
      "lease_s=%g failovers=%d job_median_s=%.2f jobs_per_s=%.2f wall_s=%.1f\n",
      flags.clients, flags.jobs, succeeded, lost, finished_twice, finished_never, ids.size(),
      reclaimed, orphans.size(), reclaim_s, flags.lease_s, failovers, median, flags.jobs / run_s,
      Seconds(bench_start));
  return lost == 0 && finished_twice == 0 && stored == flags.jobs ? 0 : 1;
}
