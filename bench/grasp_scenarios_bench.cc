// Grasp scenarios through the server path beside the tool path (issue 27, done-when 2): the
// same trials, same seeds, once as GraspPoint calls with simulated_trial over gRPC to a real
// don_server, once as `don grasp --trials N --seed S`.
//
//   grasp_scenarios_bench --model=FILE --reference_scene=DIR [--reference_frame=0]
//       (--pixel=U,V | --reference_keypoint=NAME) [--trial_objects=A,B] [--distractors=A,B]
//       [--search_min_height_mm=0] [--deformation=0.6] [--seed=100] [--trials=30]
//       [--name=scenario] [--json=FILE] [--work_dir=DIR] [--keep_data] [--skip_tool]
//       [--server_flags="--flag=value ..."]
//
// The server path: the bench writes a server data directory (--work_dir, a fresh temporary
// folder by default) holding a copy of the reference scene (ground truth included; the
// simulated trials need it) and of the model folder, indexed as if collected and trained
// there, starts the build's don_server on a free loopback port with the simulated robot
// (camera scale 1, as `don grasp`), sets the reference on the stored frame and pixel
// (SetReference, its defaults: the same multi-view reference as `don grasp`'s
// --reference-views default), then calls GraspPoint with execute and simulated_trial seeds S,
// S+1, ..., S+N-1 (trial k's trial_object is trial_objects[k % count], as `don grasp` cycles
// them). --reference_keypoint picks the pixel client-side from the reference scene's ground
// truth (grasp::ReferenceKeypointPixel, what `don grasp --reference-keypoint` does) and sends
// the keypoint in simulated_trial. Every other option is the request's default, which is `don
// grasp`'s (match threshold 1.5x the model's calibrated one, 4 views, core's pipeline
// defaults).
//
// The tool path: the build's `don grasp` with the same model, scene, frame, pixel or keypoint,
// objects, seed, trials, deformation and search height. Its per-trial lines are compared with
// the server's: a trial is identical when the outcome, the located point's error and the
// grasp's distance from the target (both to 0.1 mm, as the tool prints them), what the robot
// reported and the success at 20 and 10 mm agree.
//
// Prints both paths' totals (success at 20 mm and 10 mm, first-attempt success, located-point
// error median, wrong-object grasps) and ends with one line
// `RESULT name=... trials=... server_successes=... tool_successes=... ... identical_trials=...`.
// --json writes the totals and every trial of both paths.

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "core/grasp/grasp_pipeline.h"
#include "core/sim_robot/sim_trial.h"
#include "core/model/descriptor_model.h"
#include "core/model/model_config.h"
#include "core/model/model_folder.h"
#include "core/scene/scene_log.h"
#include "core/sim/object_library.h"
#include "grpcpp/grpcpp.h"
#include "proto/don/v1/grasping.grpc.pb.h"
#include "server/log.h"
#include "server/model_store.h"
#include "server/resource_names.h"
#include "server/scene_store.h"
#include "server/sqlite_db.h"

namespace {
namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

constexpr char kSceneId[] = "reference";
constexpr char kModelId[] = "bench-model";

struct Options {
  std::string model, reference_scene, pixel, reference_keypoint, name = "scenario", json, work_dir,
                                                                 server_flags;
  int reference_frame = 0, trials = 30;
  uint32_t seed = 100;
  std::vector<std::string> trial_objects, distractors;
  double search_min_height_mm = 0, deformation = 0.6;
  bool keep_data = false, skip_tool = false;
};

[[noreturn]] void Die(const std::string& message) {
  std::fprintf(stderr, "grasp_scenarios_bench: %s\n", message.c_str());
  std::exit(1);
}

std::vector<std::string> List(const std::string& value) {
  return absl::StrSplit(value, ',', absl::SkipEmpty());
}

Options ParseOptions(int argc, char** argv) {
  Options o;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    const size_t eq = arg.find('=');
    const std::string name = arg.substr(0, eq);
    const std::string value = eq == std::string::npos ? "" : arg.substr(eq + 1);
    const auto number = [&](double low, double high) {
      double x = 0;
      if (!absl::SimpleAtod(value, &x) || !(x >= low && x <= high)) {
        std::fprintf(stderr, "grasp_scenarios_bench: %s must be a number in [%g, %g]\n",
                     name.c_str(), low, high);
        std::exit(2);
      }
      return x;
    };
    if (name == "--model") {
      o.model = value;
    } else if (name == "--reference_scene") {
      o.reference_scene = value;
    } else if (name == "--reference_frame") {
      o.reference_frame = static_cast<int>(number(0, 1 << 30));
    } else if (name == "--pixel") {
      o.pixel = value;
    } else if (name == "--reference_keypoint") {
      o.reference_keypoint = value;
    } else if (name == "--trial_objects") {
      o.trial_objects = List(value);
    } else if (name == "--distractors") {
      o.distractors = List(value);
    } else if (name == "--search_min_height_mm") {
      o.search_min_height_mm = number(0, 1000);
    } else if (name == "--deformation") {
      o.deformation = number(0, 1);
    } else if (name == "--seed") {
      o.seed = static_cast<uint32_t>(number(1, 1 << 30));
    } else if (name == "--trials") {
      o.trials = static_cast<int>(number(1, 1000));
    } else if (name == "--name") {
      o.name = value;
    } else if (name == "--json") {
      o.json = value;
    } else if (name == "--work_dir") {
      o.work_dir = value;
    } else if (name == "--server_flags") {
      o.server_flags = value;
    } else if (name == "--keep_data") {
      o.keep_data = true;
    } else if (name == "--skip_tool") {
      o.skip_tool = true;
    } else {
      std::fprintf(stderr,
                   "grasp_scenarios_bench: unknown flag %s\nusage: grasp_scenarios_bench "
                   "--model=FILE --reference_scene=DIR [--reference_frame=0] (--pixel=U,V | "
                   "--reference_keypoint=NAME) [--trial_objects=A,B] [--distractors=A,B] "
                   "[--search_min_height_mm=0] [--deformation=0.6] [--seed=100] [--trials=30] "
                   "[--name=scenario] [--json=FILE] [--work_dir=DIR] [--keep_data] "
                   "[--skip_tool] [--server_flags=\"...\"]\n",
                   arg.c_str());
      std::exit(2);
    }
  }
  if (o.model.empty() || o.reference_scene.empty())
    Die("--model and --reference_scene are required");
  if (o.pixel.empty() == o.reference_keypoint.empty()) {
    Die("give one of --pixel=U,V and --reference_keypoint=NAME");
  }
  return o;
}

// ---------------------------------------------------------------------------------------------
// The server's data directory: the reference scene and the model, as if made there.

void CheckOk(const absl::Status& status, const std::string& what) {
  if (!status.ok()) Die(what + ": " + std::string(status.message()));
}

void SeedDataDir(const Options& o, const fs::path& data_dir) {
  fs::create_directories(data_dir);
  auto db = don::server::SqliteDb::Open(data_dir / "don.db");
  CheckOk(db.status(), "don.db");
  // The scene, copied whole (ground_truth/ included: the simulated trials read it).
  auto scenes = don::server::SceneStore::Create(db->get(), data_dir / "scenes");
  CheckOk(scenes.status(), "scene store");
  auto staging = (*scenes)->MakeStagingDir(kSceneId);
  CheckOk(staging.status(), "scene staging");
  fs::remove_all(*staging);
  fs::copy(o.reference_scene, *staging, fs::copy_options::recursive);
  auto log = don::scene::SceneLog::Open(*staging);
  CheckOk(log.status(), "reference scene");
  don::server::SceneRecord scene;
  scene.id = kSceneId;
  scene.frame_count = static_cast<int>(log->frames().size());
  CheckOk((*scenes)->Commit(scene), "scene commit");
  // The model folder's files, indexed with what the server serves it by.
  auto folder = don::model::ReadModelFolder(o.model);
  CheckOk(folder.status(), "model folder");
  auto network = don::model::DescriptorModel::Load(folder->weights_path.string());
  CheckOk(network.status(), "model weights");
  auto models = don::server::ModelStore::Create(db->get(), data_dir / "models");
  CheckOk(models.status(), "model store");
  auto training = (*models)->TrainingDir(kModelId);
  CheckOk(training.status(), "model folder");
  for (const char* file : {don::model::kWeightsFileName, don::model::kConfigFileName,
                           don::model::kDescriptorStatsFileName}) {
    if (fs::exists(folder->dir / file)) {
      fs::copy_file(folder->dir / file, *training / file, fs::copy_options::overwrite_existing);
    }
  }
  const don::model::ModelConfig& config = (*network)->config();
  don::server::ModelRecord model;
  model.id = kModelId;
  model.preset = "imported by grasp_scenarios_bench";
  model.backbone = don::model::BackboneName(config.backbone);
  model.descriptor_dim = config.descriptor_dim;
  model.normalize_descriptors = config.normalize_descriptors;
  model.image_width = folder->image_width;
  model.image_height = folder->image_height;
  CheckOk((*models)->Commit(model), "model commit");
}

class ServerProcess {
 public:
  ServerProcess(const fs::path& root, const std::string& extra_flags) {
    const fs::path port_file = root / "port";
    fs::remove(port_file);
    pid_ = fork();
    if (pid_ == 0) {
      const int fd = open((root / "server.log").c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
      dup2(fd, STDERR_FILENO);
      std::vector<std::string> args = {
          DON_SERVER_PATH,         "--data_dir=" + (root / "data").string(),
          "--address=127.0.0.1:0", "--shutdown_grace_s=1",
          "--metrics_address=",    "--port_file=" + port_file.string()};
      std::istringstream extra(extra_flags);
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
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    if (port_ == 0) Die("don_server did not start within 180 s");
  }
  ~ServerProcess() {
    if (pid_ > 0) {
      kill(pid_, SIGTERM);
      waitpid(pid_, nullptr, 0);
    }
  }
  std::shared_ptr<grpc::Channel> NewChannel() const {
    return grpc::CreateChannel("127.0.0.1:" + std::to_string(port_),
                               grpc::InsecureChannelCredentials());
  }

 private:
  pid_t pid_ = -1;
  int port_ = 0;
};

// ---------------------------------------------------------------------------------------------
// One trial as both paths report it.

struct Trial {
  std::string outcome;          // MATCH_FOUND, NO_MATCH, ...
  double point_error_mm = NAN;  // located point's error
  double grasp_error_mm = NAN;  // the final grasp's distance from the target
  std::string execution;        // "held sneakers_single", "not held: ...", ...
  bool success = false, tight_success = false, first_attempt_success = false;
  bool wrong_object = false;
  double seconds = 0;  // GraspPoint's latency.total_s (server path)

  // What the tool prints of a trial, for the comparison.
  std::string Key() const {
    return absl::StrFormat("%s|%.1f|%.1f|%s|%d|%d", outcome, point_error_mm, grasp_error_mm,
                           execution, success, tight_success);
  }
};

struct Totals {
  int trials = 0, successes = 0, tight_successes = 0, first_attempt_successes = 0, wrong_object = 0,
      located = 0;
  double median_point_error_mm = NAN;
};

// As `don grasp`'s RESULT line (tools/grasp_report.cc): the median is the upper middle error.
Totals Sum(const std::vector<Trial>& trials) {
  Totals t;
  std::vector<double> errors;
  for (const Trial& trial : trials) {
    ++t.trials;
    t.successes += trial.success;
    t.tight_successes += trial.tight_success;
    t.first_attempt_successes += trial.first_attempt_success;
    t.wrong_object += trial.wrong_object;
    if (!std::isnan(trial.point_error_mm)) errors.push_back(trial.point_error_mm);
  }
  std::sort(errors.begin(), errors.end());
  t.located = static_cast<int>(errors.size());
  if (!errors.empty()) t.median_point_error_mm = errors[errors.size() / 2];
  return t;
}

std::string ExecutionText(const don::v1::GraspPointResponse& response) {
  if (!response.executed()) return "not executed";
  const don::v1::GraspExecution& e = response.execution();
  if (!e.contact()) return "no contact: " + e.detail();
  if (!e.held()) return "not held: " + e.detail();
  return "held " + e.object_name();
}

// The reference pixel: --pixel, or the keypoint's ground-truth projection.
std::pair<int, int> ReferencePixel(const Options& o) {
  if (!o.pixel.empty()) {
    const std::vector<std::string> parts = absl::StrSplit(o.pixel, ',');
    int u = -1, v = -1;
    if (parts.size() != 2 || !absl::SimpleAtoi(parts[0], &u) || !absl::SimpleAtoi(parts[1], &v)) {
      Die("--pixel needs U,V");
    }
    return {u, v};
  }
  auto library = don::sim::ObjectLibrary::Create();
  CheckOk(library.status(), "object library");
  auto click = don::grasp::ReferenceKeypointPixel(o.reference_scene, o.reference_frame,
                                                  o.reference_keypoint, *library);
  CheckOk(click.status(), "--reference_keypoint");
  std::printf("reference keypoint '%s' of %s at pixel (%d, %d)\n", o.reference_keypoint.c_str(),
              click->object_name.c_str(), click->u, click->v);
  return {click->u, click->v};
}

std::vector<Trial> RunServerPath(const Options& o, const fs::path& root, int u, int v,
                                 double* wall_s) {
  SeedDataDir(o, root / "data");
  ServerProcess server(root, o.server_flags);
  auto grasping = don::v1::GraspingService::NewStub(server.NewChannel());
  don::v1::SetReferenceRequest set;
  set.set_model(don::server::MakeName("models", kModelId));
  set.mutable_image()->set_frame(absl::StrCat("scenes/", kSceneId, "/frames/", o.reference_frame));
  set.set_u(u);
  set.set_v(v);
  set.set_display_name(o.name);
  don::v1::Reference reference;
  {
    grpc::ClientContext context;
    const grpc::Status status = grasping->SetReference(&context, set, &reference);
    if (!status.ok()) Die("SetReference: " + status.error_message());
  }
  std::printf("server: %s, descriptor averaged over %d view(s)%s\n", reference.name().c_str(),
              reference.views_averaged(),
              reference.single_view_reason().empty()
                  ? ""
                  : (" (" + reference.single_view_reason() + ")").c_str());
  std::vector<Trial> trials;
  const auto start = Clock::now();
  for (int k = 0; k < o.trials; ++k) {
    don::v1::GraspPointRequest request;
    request.set_reference(reference.name());
    request.set_execute(true);
    request.set_search_min_height_m(o.search_min_height_mm / 1000.0);
    don::v1::SimulatedTrial* trial = request.mutable_simulated_trial();
    trial->set_seed(o.seed + static_cast<uint32_t>(k));
    trial->set_deformation(o.deformation);
    trial->set_keypoint(o.reference_keypoint);
    if (!o.trial_objects.empty()) {
      trial->set_trial_object(o.trial_objects[static_cast<size_t>(k) % o.trial_objects.size()]);
    }
    for (const std::string& name : o.distractors) trial->add_distractors(name);
    don::v1::GraspPointResponse response;
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(300));
    const grpc::Status status = grasping->GraspPoint(&context, request, &response);
    if (!status.ok()) Die(absl::StrCat("GraspPoint, trial ", k, ": ", status.error_message()));
    const don::v1::SimulatedTrialResult& result = response.simulated_trial();
    Trial t;
    t.outcome = don::grasp::GraspPointResultName(
        static_cast<don::grasp::GraspPointResult>(response.outcome() - 1));
    if (result.has_point_error_m()) t.point_error_mm = 1e3 * result.point_error_m();
    if (result.has_grasp_error_m()) t.grasp_error_mm = 1e3 * result.grasp_error_m();
    t.execution = ExecutionText(response);
    t.success = result.success();
    t.tight_success = result.tight_success();
    t.first_attempt_success = result.first_attempt_success();
    t.wrong_object = result.wrong_object();
    t.seconds = response.latency().total_s();
    std::printf(
        "server trial %d (seed %u): %s; located point error %.1f mm; grasp %.1f mm from "
        "target; %s; %s\n",
        k, o.seed + k, t.outcome.c_str(), t.point_error_mm, t.grasp_error_mm, t.execution.c_str(),
        t.success ? (t.tight_success ? "SUCCESS (within 10 mm)" : "SUCCESS") : "failed");
    std::fflush(stdout);
    trials.push_back(t);
  }
  *wall_s = std::chrono::duration<double>(Clock::now() - start).count();
  return trials;
}

// `don grasp`'s trial line: "trial K[ (object)]: OUTCOME; located point error X mm; grasp Y mm
// from target (nearest finger Z mm); EXECUTION; SUCCESS (within 10 mm)|SUCCESS|failed[ (...)]".
bool ParseToolTrial(const std::string& line, int* index, Trial* t) {
  if (line.rfind("trial ", 0) != 0 || line.find("(target absent)") != std::string::npos) {
    return false;
  }
  const size_t colon = line.find(": ");
  const size_t located = line.find("; located point error ");
  const size_t grasp = line.find(" mm; grasp ");
  const size_t finger = line.find(" mm from target (nearest finger ");
  const size_t execution = line.find(" mm); ");
  if (colon == std::string::npos || located == std::string::npos || grasp == std::string::npos ||
      finger == std::string::npos || execution == std::string::npos) {
    return false;
  }
  if (!absl::SimpleAtoi(line.substr(6, line.find_first_of(" :", 6) - 6), index)) return false;
  t->outcome = line.substr(colon + 2, located - colon - 2);
  const size_t point_at = located + std::string("; located point error ").size();
  if (!absl::SimpleAtod(line.substr(point_at, grasp - point_at), &t->point_error_mm)) {
    t->point_error_mm = NAN;  // "nan"
  }
  const size_t grasp_at = grasp + std::string(" mm; grasp ").size();
  if (!absl::SimpleAtod(line.substr(grasp_at, finger - grasp_at), &t->grasp_error_mm)) {
    t->grasp_error_mm = NAN;
  }
  const std::string rest = line.substr(execution + std::string(" mm); ").size());
  size_t status = std::string::npos;
  for (const char* word : {"; SUCCESS", "; failed"}) status = std::min(status, rest.find(word));
  if (status == std::string::npos) return false;
  t->execution = rest.substr(0, status);
  t->success = rest.compare(status, 9, "; SUCCESS") == 0;
  t->tight_success = rest.compare(status, 24, "; SUCCESS (within 10 mm)") == 0;
  return true;
}

// `don grasp`'s RESULT line as key=value.
std::map<std::string, std::string> ParseResult(const std::string& line) {
  std::map<std::string, std::string> values;
  for (const absl::string_view piece : absl::StrSplit(line.substr(7), ' ', absl::SkipEmpty())) {
    const std::string pair(piece);
    const size_t eq = pair.find('=');
    if (eq != std::string::npos) values[pair.substr(0, eq)] = pair.substr(eq + 1);
  }
  return values;
}

std::vector<Trial> RunToolPath(const Options& o, const fs::path& root, Totals* reported,
                               double* wall_s) {
  std::vector<std::string> args = {DON_TOOL_PATH,
                                   "grasp",
                                   "--model",
                                   o.model,
                                   "--reference-scene",
                                   o.reference_scene,
                                   "--reference-frame",
                                   std::to_string(o.reference_frame),
                                   "--trials",
                                   std::to_string(o.trials),
                                   "--seed",
                                   std::to_string(o.seed),
                                   "--deformation",
                                   absl::StrFormat("%g", o.deformation)};
  if (!o.pixel.empty()) args.insert(args.end(), {"--pixel", o.pixel});
  if (!o.reference_keypoint.empty()) {
    args.insert(args.end(), {"--reference-keypoint", o.reference_keypoint});
  }
  if (!o.trial_objects.empty()) {
    args.insert(args.end(), {"--trial-objects", absl::StrJoin(o.trial_objects, ",")});
  }
  if (!o.distractors.empty()) {
    args.insert(args.end(), {"--distractors", absl::StrJoin(o.distractors, ",")});
  }
  if (o.search_min_height_mm > 0) {
    args.insert(args.end(),
                {"--search-min-height-mm", absl::StrFormat("%g", o.search_min_height_mm)});
  }
  const fs::path log_path = root / "don_grasp.log";
  std::printf("tool: %s > %s\n", absl::StrJoin(args, " ").c_str(), log_path.c_str());
  std::fflush(stdout);
  const auto start = Clock::now();
  const pid_t pid = fork();
  if (pid == 0) {
    const int fd = open(log_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    dup2(fd, STDOUT_FILENO);
    dup2(fd, STDERR_FILENO);
    std::vector<char*> argv;
    for (std::string& arg : args) argv.push_back(arg.data());
    argv.push_back(nullptr);
    execv(DON_TOOL_PATH, argv.data());
    _exit(127);
  }
  int wstatus = 0;
  waitpid(pid, &wstatus, 0);
  *wall_s = std::chrono::duration<double>(Clock::now() - start).count();
  if (!WIFEXITED(wstatus) || WEXITSTATUS(wstatus) != 0) {
    Die("don grasp failed; see " + log_path.string());
  }
  std::vector<Trial> trials(o.trials);
  std::vector<bool> seen(o.trials, false);
  std::ifstream in(log_path);
  bool have_result = false;
  for (std::string line; std::getline(in, line);) {
    int index = -1;
    Trial t;
    if (ParseToolTrial(line, &index, &t) && index >= 0 && index < o.trials) {
      trials[index] = t;
      seen[index] = true;
    } else if (line.rfind("RESULT ", 0) == 0) {
      const auto values = ParseResult(line);
      const auto get = [&](const std::string& key) {
        const auto it = values.find(key);
        double x = NAN;
        if (it != values.end()) (void)absl::SimpleAtod(it->second, &x);
        return x;
      };
      reported->trials = static_cast<int>(get("trials"));
      reported->successes = static_cast<int>(get("successes"));
      reported->tight_successes = static_cast<int>(get("successes_10mm"));
      reported->first_attempt_successes = static_cast<int>(get("first_attempt_successes"));
      reported->wrong_object = static_cast<int>(get("wrong_object_grasps"));
      reported->located = static_cast<int>(get("located"));
      reported->median_point_error_mm = get("median_point_error_mm");
      have_result = true;
    }
  }
  if (!have_result || std::count(seen.begin(), seen.end(), true) != o.trials) {
    Die("could not read every trial and the RESULT line of " + log_path.string());
  }
  // The tool prints no first-attempt flag per trial; without retries it is the trial's success.
  for (Trial& t : trials) t.first_attempt_success = t.success;
  return trials;
}

std::string Json(const Trial& t) {
  const auto number = [](double x) {
    return std::isnan(x) ? std::string("null") : absl::StrFormat("%.3f", x);
  };
  std::string execution;
  for (const char c : t.execution) {
    if (c == '"' || c == '\\') execution.push_back('\\');
    if (static_cast<unsigned char>(c) >= 0x20) execution.push_back(c);
  }
  return absl::StrFormat(
      "{\"outcome\": \"%s\", \"point_error_mm\": %s, \"grasp_error_mm\": %s, \"execution\": "
      "\"%s\", \"success\": %s, \"tight_success\": %s, \"wrong_object\": %s}",
      t.outcome, number(t.point_error_mm), number(t.grasp_error_mm), execution,
      t.success ? "true" : "false", t.tight_success ? "true" : "false",
      t.wrong_object ? "true" : "false");
}

void PrintTotals(const char* path, const Totals& t, double wall_s) {
  std::printf(
      "%s: %d/%d at 20 mm, %d/%d at 10 mm, first attempt %d/%d, located %d, located-point "
      "error median %.1f mm, wrong-object grasps %d; %.0f s\n",
      path, t.successes, t.trials, t.tight_successes, t.trials, t.first_attempt_successes, t.trials,
      t.located, t.median_point_error_mm, t.wrong_object, wall_s);
}

}  // namespace

int main(int argc, char** argv) {
  const Options o = ParseOptions(argc, argv);
  don::server::SetLoggingEnabled(false);
  const fs::path root = o.work_dir.empty() ? fs::temp_directory_path() /
                                                 ("don_grasp_scenarios_" + std::to_string(getpid()))
                                           : fs::path(o.work_dir);
  if (fs::exists(root / "data")) Die((root / "data").string() + " exists; give a new --work_dir");
  fs::create_directories(root);
  const auto [u, v] = ReferencePixel(o);
  std::printf("scenario %s: reference pixel (%d, %d) of frame %d of %s; seeds %u..%u\n",
              o.name.c_str(), u, v, o.reference_frame, o.reference_scene.c_str(), o.seed,
              o.seed + o.trials - 1);

  double server_wall_s = 0, tool_wall_s = 0;
  const std::vector<Trial> served = RunServerPath(o, root, u, v, &server_wall_s);
  const Totals server = Sum(served);
  Totals tool_reported;
  std::vector<Trial> tool;
  if (!o.skip_tool) tool = RunToolPath(o, root, &tool_reported, &tool_wall_s);
  const Totals tool_totals = Sum(tool);
  if (!o.skip_tool && (tool_totals.successes != tool_reported.successes ||
                       tool_totals.tight_successes != tool_reported.tight_successes ||
                       tool_totals.located != tool_reported.located)) {
    Die("the tool's trial lines do not add up to its RESULT line");
  }
  int identical = 0;
  for (size_t k = 0; k < tool.size(); ++k) {
    if (served[k].Key() == tool[k].Key()) {
      ++identical;
    } else {
      std::printf("trial %zu (seed %u) differs:\n  server %s\n  tool   %s\n", k,
                  o.seed + static_cast<uint32_t>(k), served[k].Key().c_str(),
                  tool[k].Key().c_str());
    }
  }
  std::vector<double> seconds;
  for (const Trial& t : served) seconds.push_back(t.seconds);
  std::sort(seconds.begin(), seconds.end());

  PrintTotals("server path (GraspPoint over gRPC)", server, server_wall_s);
  if (!o.skip_tool) {
    PrintTotals("tool path (don grasp)", tool_reported, tool_wall_s);
    std::printf("identical trials: %d of %d\n", identical, o.trials);
  }
  std::printf(
      "RESULT name=%s trials=%d seed=%u server_successes=%d server_successes_10mm=%d "
      "server_first_attempt_successes=%d server_located=%d server_median_point_error_mm=%.1f "
      "server_wrong_object_grasps=%d tool_successes=%d tool_successes_10mm=%d "
      "tool_first_attempt_successes=%d tool_located=%d tool_median_point_error_mm=%.1f "
      "tool_wrong_object_grasps=%d identical_trials=%d server_call_median_s=%.2f\n",
      o.name.c_str(), o.trials, o.seed, server.successes, server.tight_successes,
      server.first_attempt_successes, server.located, server.median_point_error_mm,
      server.wrong_object, tool_reported.successes, tool_reported.tight_successes,
      tool_reported.first_attempt_successes, tool_reported.located,
      tool_reported.median_point_error_mm, tool_reported.wrong_object, o.skip_tool ? -1 : identical,
      seconds[seconds.size() / 2]);

  if (!o.json.empty()) {
    std::ofstream out(o.json);
    out << "{\"name\": \"" << o.name << "\", \"seed\": " << o.seed << ", \"trials\": " << o.trials
        << ", \"identical_trials\": " << (o.skip_tool ? -1 : identical) << ",\n \"server\": [";
    for (size_t k = 0; k < served.size(); ++k) out << (k ? ",\n  " : "\n  ") << Json(served[k]);
    out << "],\n \"tool\": [";
    for (size_t k = 0; k < tool.size(); ++k) out << (k ? ",\n  " : "\n  ") << Json(tool[k]);
    out << "]}\n";
  }
  if (!o.keep_data) fs::remove_all(root / "data");
  return 0;
}
