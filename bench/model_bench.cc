// Training step time: the project's C++ DescriptorNet step against the PyTorch reference
// (bench/pytorch_step_reference.py, run with /usr/bin/python3), same architecture, resolution,
// loss and optimiser, in one run (issue 4, "Done when" item 1).
//
// One step = forward of an image pair (batch of 2, BatchNorm in training mode), a pixelwise
// contrastive loss on random pixels (M matches, K non-matches per match, margin 0.5,
// hard-negative scaling), backward, Adam (lr 1e-4, weight decay 1e-4). The two sides alternate per
// configuration so that load from other processes hits both alike.
//
// Both sides run under tcmalloc when /usr/lib/x86_64-linux-gnu/libtcmalloc.so.4 exists (the
// bench re-executes itself with LD_PRELOAD; the Python child inherits it): fresh memory is
// expensive on this VM (DESIGN.md, "Build facts measured"). --tcmalloc=0 runs both with glibc.
//
//   build-model/model_bench [--steps=3] [--rounds=1] [--warmup=1] [--threads=2] [--matches=5000]
//       [--non_matches=150] [--configs=r34_640,r34_320,r18_320] [--tcmalloc=1]
//       [--python=/usr/bin/python3] [--script=bench/pytorch_step_reference.py]
// Prints wall-clock and process-CPU seconds per step (mean over the timed steps; with --rounds=R
// the C++ / PyTorch alternation repeats R times and the fastest round of each side counts). Ends
// with one line (wall-clock s/step, ratio = C++ / PyTorch; then the CPU-time ratios):
//   RESULT r34_640_cpp_s=... r34_640_torch_s=... ratio_r34_640=... ... cpu_ratio_r34_640=... ...
//
// Links don_model and Torch (see CMakeLists.txt).

#include <time.h>
#include <torch/torch.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <sstream>
#include <string>
#include <vector>

#include "core/model/descriptor_net.h"

namespace {

using don::model::Backbone;
using don::model::DescriptorNet;
using don::model::ModelConfig;

constexpr char kTcmalloc[] = "/usr/lib/x86_64-linux-gnu/libtcmalloc.so.4";

struct BenchConfig {
  std::string name;  // r34_640
  Backbone backbone;
  int width, height;
};

struct Options {
  int steps = 3;
  int rounds = 1;
  int warmup = 1;
  int threads = 2;
  int matches = 5000;
  int non_matches = 150;
  int dim = 3;
  bool tcmalloc = true;
  std::string configs = "r34_640,r34_320,r18_320";
  std::string python = "/usr/bin/python3";
  std::string script;
};

std::string DefaultScript() { return std::string(DON_BENCH_DIR) + "/pytorch_step_reference.py"; }

bool ParseFlag(const std::string& arg, const std::string& name, std::string* value) {
  const std::string prefix = "--" + name + "=";
  if (arg.rfind(prefix, 0) != 0) return false;
  *value = arg.substr(prefix.size());
  return true;
}

Options ParseOptions(int argc, char** argv) {
  Options options;
  options.script = DefaultScript();
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    std::string value;
    if (ParseFlag(arg, "steps", &value)) {
      options.steps = std::stoi(value);
    } else if (ParseFlag(arg, "rounds", &value)) {
      options.rounds = std::stoi(value);
    } else if (ParseFlag(arg, "warmup", &value)) {
      options.warmup = std::stoi(value);
    } else if (ParseFlag(arg, "threads", &value)) {
      options.threads = std::stoi(value);
    } else if (ParseFlag(arg, "matches", &value)) {
      options.matches = std::stoi(value);
    } else if (ParseFlag(arg, "non_matches", &value)) {
      options.non_matches = std::stoi(value);
    } else if (ParseFlag(arg, "dim", &value)) {
      options.dim = std::stoi(value);
    } else if (ParseFlag(arg, "tcmalloc", &value)) {
      options.tcmalloc = value != "0" && value != "false";
    } else if (ParseFlag(arg, "configs", &value)) {
      options.configs = value;
    } else if (ParseFlag(arg, "python", &value)) {
      options.python = value;
    } else if (ParseFlag(arg, "script", &value)) {
      options.script = value;
    } else {
      std::fprintf(stderr, "unknown argument %s (see the header of bench/model_bench.cc)\n",
                   arg.c_str());
      std::exit(2);
    }
  }
  if (options.steps < 1 || options.rounds < 1 || options.warmup < 0 || options.threads < 1) {
    std::fprintf(stderr, "need --steps >= 1, --rounds >= 1, --warmup >= 0, --threads >= 1\n");
    std::exit(2);
  }
  return options;
}

std::vector<BenchConfig> ParseConfigs(const std::string& list) {
  std::vector<BenchConfig> configs;
  std::stringstream stream(list);
  std::string name;
  while (std::getline(stream, name, ',')) {
    BenchConfig config{name, Backbone::kResNet34, 0, 0};
    if (name.rfind("r18_", 0) == 0) {
      config.backbone = Backbone::kResNet18;
    } else if (name.rfind("r34_", 0) != 0) {
      std::fprintf(stderr, "config %s: expected r18_<width> or r34_<width>\n", name.c_str());
      std::exit(2);
    }
    config.width = std::stoi(name.substr(4));
    config.height = config.width * 3 / 4;
    configs.push_back(config);
  }
  return configs;
}

// The same loss as bench/pytorch_step_reference.py's contrastive_loss, op for op.
torch::Tensor ContrastiveLoss(const torch::Tensor& descriptors, int64_t matches,
                              int64_t non_matches_per_match, double margin = 0.5) {
  const int64_t dim = descriptors.size(1);
  const int64_t pixels = descriptors.size(2) * descriptors.size(3);
  const torch::Tensor flat_a = descriptors[0].reshape({dim, pixels});
  const torch::Tensor flat_b = descriptors[1].reshape({dim, pixels});
  const torch::Tensor index_a = torch::randint(pixels, {matches}, torch::kLong);
  const torch::Tensor index_b = torch::randint(pixels, {matches}, torch::kLong);
  const torch::Tensor index_non =
      torch::randint(pixels, {matches * non_matches_per_match}, torch::kLong);
  const torch::Tensor a = flat_a.index_select(1, index_a);
  const torch::Tensor b = flat_b.index_select(1, index_b);
  const torch::Tensor match_loss = (a - b).pow(2).sum(0).mean();
  const torch::Tensor a_repeated = a.repeat_interleave(non_matches_per_match, 1);
  const torch::Tensor non = flat_b.index_select(1, index_non);
  const torch::Tensor distance = (a_repeated - non).pow(2).sum(0).add(1e-12).sqrt();
  const torch::Tensor hinge = torch::relu(margin - distance).pow(2);
  const torch::Tensor hard = (hinge > 0).sum().clamp_min(1);
  return match_loss + hinge.sum() / hard;
}

// Seconds per step: wall clock, and CPU time of the whole process (all threads), which is less
// sensitive to other processes competing for the two cores.
struct StepTime {
  double wall_s = -1;
  double cpu_s = -1;
};

double ProcessCpuSeconds() {
  timespec t{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}

StepTime TimeCppSteps(const BenchConfig& config, const Options& options, double* last_loss) {
  torch::manual_seed(0);
  ModelConfig model_config;
  model_config.backbone = config.backbone;
  model_config.descriptor_dim = options.dim;
  DescriptorNet net(model_config);
  net->train();
  torch::optim::Adam optimizer(net->parameters(),
                               torch::optim::AdamOptions(1e-4).weight_decay(1e-4));
  const torch::Tensor rgb =
      torch::randint(0, 256, {2, config.height, config.width, 3}, torch::kUInt8);
  double elapsed = 0;
  double cpu = 0;
  for (int step = 0; step < options.warmup + options.steps; ++step) {
    const auto start = std::chrono::steady_clock::now();
    const double cpu_start = ProcessCpuSeconds();
    optimizer.zero_grad();
    const torch::Tensor descriptors = net->forward(net->NormalizeImages(rgb));
    torch::Tensor loss = ContrastiveLoss(descriptors, options.matches, options.non_matches);
    loss.backward();
    optimizer.step();
    const double seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    const double cpu_seconds = ProcessCpuSeconds() - cpu_start;
    if (step >= options.warmup) {
      elapsed += seconds;
      cpu += cpu_seconds;
    }
    *last_loss = loss.item<double>();
  }
  return {elapsed / options.steps, cpu / options.steps};
}

// Runs the PyTorch reference for one configuration; negative times if it failed.
StepTime TimePythonSteps(const BenchConfig& config, const Options& options) {
  std::ostringstream command;
  command << options.python << " " << options.script << " --configs "
          << (config.backbone == Backbone::kResNet18 ? "resnet18:" : "resnet34:") << config.width
          << "x" << config.height << " --steps " << options.steps << " --warmup " << options.warmup
          << " --threads " << options.threads << " --dim " << options.dim << " --matches "
          << options.matches << " --non-matches " << options.non_matches << " 2>&1";
  FILE* pipe = popen(command.str().c_str(), "r");
  if (pipe == nullptr) return {};
  StepTime time;
  char line[4096];
  std::string output;
  while (std::fgets(line, sizeof(line), pipe) != nullptr) {
    output += line;
    const char* wall = std::strstr(line, " s_per_step=");
    const char* cpu = std::strstr(line, " cpu_s_per_step=");
    if (std::strncmp(line, "PYTORCH_STEP", 12) == 0 && wall != nullptr && cpu != nullptr) {
      time.wall_s = std::atof(wall + std::strlen(" s_per_step="));
      time.cpu_s = std::atof(cpu + std::strlen(" cpu_s_per_step="));
    }
  }
  const int status = pclose(pipe);
  if (status != 0 || time.wall_s < 0) {
    std::fprintf(stderr, "PyTorch reference failed (%s):\n%s\n", command.str().c_str(),
                 output.c_str());
    return {};
  }
  return time;
}

}  // namespace

int main(int argc, char** argv) {
  const Options options = ParseOptions(argc, argv);
  const char* preload = std::getenv("LD_PRELOAD");
  const bool preloaded = preload != nullptr && std::strstr(preload, "tcmalloc") != nullptr;
  if (options.tcmalloc && !preloaded && access(kTcmalloc, R_OK) == 0) {
    // Re-execute under tcmalloc; the Python child inherits LD_PRELOAD.
    setenv("LD_PRELOAD", kTcmalloc, 1);
    execv("/proc/self/exe", argv);
    std::perror("re-executing under tcmalloc failed; continuing with glibc malloc");
  }
  if (!options.tcmalloc && preloaded) unsetenv("LD_PRELOAD");
  const bool with_tcmalloc = options.tcmalloc && std::getenv("LD_PRELOAD") != nullptr;
  torch::set_num_threads(options.threads);
  std::printf(
      "model_bench: %d threads, %d warm-up + %d timed steps, D=%d, %d matches x %d "
      "non-matches, allocator %s (both sides)\n",
      options.threads, options.warmup, options.steps, options.dim, options.matches,
      options.non_matches, with_tcmalloc ? "tcmalloc" : "glibc");
  std::fflush(stdout);

  std::ostringstream result, cpu_result;
  result << "RESULT";
  bool ok = true;
  for (const BenchConfig& config : ParseConfigs(options.configs)) {
    // `rounds` alternations of C++ and PyTorch; the fastest round of each side counts.
    StepTime cpp, reference;
    for (int round = 0; round < options.rounds; ++round) {
      double loss = 0;
      const StepTime c = TimeCppSteps(config, options, &loss);
      std::printf("%s %dx%d round %d\n  c++:   s_per_step=%.4f cpu_s_per_step=%.4f loss=%.4f\n",
                  config.name.c_str(), config.width, config.height, round, c.wall_s, c.cpu_s, loss);
      std::fflush(stdout);
      const StepTime r = TimePythonSteps(config, options);
      if (r.wall_s <= 0) {
        ok = false;
        break;
      }
      std::printf("  torch: s_per_step=%.4f cpu_s_per_step=%.4f\n", r.wall_s, r.cpu_s);
      std::fflush(stdout);
      if (cpp.wall_s < 0 || c.wall_s < cpp.wall_s) cpp.wall_s = c.wall_s;
      if (cpp.cpu_s < 0 || c.cpu_s < cpp.cpu_s) cpp.cpu_s = c.cpu_s;
      if (reference.wall_s < 0 || r.wall_s < reference.wall_s) reference.wall_s = r.wall_s;
      if (reference.cpu_s < 0 || r.cpu_s < reference.cpu_s) reference.cpu_s = r.cpu_s;
    }
    if (reference.wall_s <= 0) continue;
    std::printf("%s: c++/torch wall ratio %.3f, cpu-time ratio %.3f\n", config.name.c_str(),
                cpp.wall_s / reference.wall_s, cpp.cpu_s / reference.cpu_s);
    std::fflush(stdout);
    char fields[256];
    std::snprintf(fields, sizeof(fields), " %s_cpp_s=%.4f %s_torch_s=%.4f ratio_%s=%.3f",
                  config.name.c_str(), cpp.wall_s, config.name.c_str(), reference.wall_s,
                  config.name.c_str(), cpp.wall_s / reference.wall_s);
    result << fields;
    std::snprintf(fields, sizeof(fields), " cpu_ratio_%s=%.3f", config.name.c_str(),
                  cpp.cpu_s / reference.cpu_s);
    cpu_result << fields;
  }
  result << cpu_result.str();
  std::printf("%s\n", result.str().c_str());
  return ok ? 0 : 1;
}

