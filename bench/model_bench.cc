// Training step and inference time of the project's C++ DescriptorNet in fp32 and bf16 against
// the PyTorch reference (bench/pytorch_step_reference.py, run with /usr/bin/python3) in fp32 and
// in PyTorch's best CPU configuration (bf16 autocast + channels-last), in one run (issues 4, 28).
//
// Configurations (--configs, comma-separated):
//   cpu_default      the cpu-default preset's step: ResNet-18 + FPN decoder, 160x120, D=16 unit
//                    descriptors, 2 pairs per step (batch 4), NT-Xent per pair over 1,024
//                    matches x (1 true + 1,536 pool pixels), temperature 0.07
//   r34_640, r34_320, r18_320
//                    the paper's ResNet-34-8s (or ResNet-18-8s) pair step at W x 3W/4, D=3: the
//                    pixelwise contrastive loss on random pixels (--matches x --non_matches,
//                    margin 0.5, hard-negative scaling)
//   infer_cpu_default_160, infer_cpu_default_320, infer_cpu_default_640, infer_r34_640
//                    descriptor inference of one image (eval mode, no autograd, descriptors to
//                    H x W x D float32 as DescriptorModel::Compute returns them)
// Every step: forward (BatchNorm in training mode), loss, backward, Adam (lr 1e-4, weight decay
// 1e-4). Per round the four variants run one after another (C++ fp32, C++ bf16, PyTorch fp32,
// PyTorch bf16), so load from other processes hits all alike; the fastest round of each counts.
// C++ bf16 is DescriptorNet with Precision::kBf16 (autocast to bfloat16, channels-last weights
// and inputs, float32 master weights, optimizer state and loss).
//
// Both sides run under tcmalloc when /usr/lib/x86_64-linux-gnu/libtcmalloc.so.4 exists (the
// bench re-executes itself with LD_PRELOAD; the Python child inherits it): fresh memory is
// expensive on this VM (DESIGN.md, "Build facts measured"). --tcmalloc=0 runs both with glibc
// (the C++ side then uses don::common::UseCachingMallocPolicy, as don and don_server do;
// --malloc_policy=0 leaves glibc's defaults, as every inference path had before issue 28).
//
//   build/model_bench [--steps=N] [--rounds=1] [--warmup=1] [--threads=2] [--matches=5000]
//       [--non_matches=150] [--configs=cpu_default,r34_640,infer_cpu_default_160,
//       infer_cpu_default_640] [--tcmalloc=1] [--malloc_policy=1] [--python=/usr/bin/python3]
//       [--script=bench/pytorch_step_reference.py]
// --steps defaults per configuration (cpu_default 10, 640x480 steps 2, inference 10, others 3).
// Prints wall-clock and process-CPU seconds per step. Ends with one line: per configuration the
// four wall-clock times (s), then the ratios bf16/fp32 (C++), C++ bf16 / PyTorch best, C++ fp32
// / PyTorch fp32; then the same three ratios of process-CPU time (cpu_ prefix), the figure to
// read on a shared machine (with --threads=1 it is free of thread-pool spinning too):
//   RESULT cpu_default_cpp_fp32_s=... cpu_default_cpp_bf16_s=... cpu_default_torch_fp32_s=...
//       cpu_default_torch_bf16_s=... cpu_default_bf16_speedup=... cpu_default_vs_torch_best=...
//       cpu_default_fp32_vs_torch_fp32=... ... cpu_default_cpu_bf16_speedup=... ...
//
// Links don_common, don_model and Torch (see CMakeLists.txt).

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

#include "core/common/allocator_policy.h"
#include "core/model/descriptor_net.h"

namespace {

using don::model::Backbone;
using don::model::Decoder;
using don::model::DescriptorNet;
using don::model::ModelConfig;
using don::model::Precision;

constexpr char kTcmalloc[] = "/usr/lib/x86_64-linux-gnu/libtcmalloc.so.4";

struct BenchConfig {
  std::string name;  // r34_640
  ModelConfig model;
  bool train = true;
  bool ntxent = false;  // cpu-default loss (else the paper's contrastive loss)
  int width = 0, height = 0, batch = 2;
  int steps = 3;
  int matches = 0, non_matches = 0;
};

struct Options {
  int steps = 0;  // 0: per configuration
  int rounds = 1;
  int warmup = 1;
  int threads = 2;
  int matches = 5000;
  int non_matches = 150;
  int dim = 3;
  bool tcmalloc = true;
  bool malloc_policy = true;
  std::string configs = "cpu_default,r34_640,infer_cpu_default_160,infer_cpu_default_640";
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
    } else if (ParseFlag(arg, "malloc_policy", &value)) {
      options.malloc_policy = value != "0" && value != "false";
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
  if (options.steps < 0 || options.rounds < 1 || options.warmup < 0 || options.threads < 1) {
    std::fprintf(stderr, "need --steps >= 1, --rounds >= 1, --warmup >= 0, --threads >= 1\n");
    std::exit(2);
  }
  return options;
}

ModelConfig CpuDefaultNetwork() {
  ModelConfig model;  // core/training/presets.cc, "cpu-default"
  model.backbone = Backbone::kResNet18;
  model.decoder = Decoder::kFpn;
  model.descriptor_dim = 16;
  model.normalize_descriptors = true;
  return model;
}

std::vector<BenchConfig> ParseConfigs(const Options& options) {
  std::vector<BenchConfig> configs;
  std::stringstream stream(options.configs);
  std::string name;
  while (std::getline(stream, name, ',')) {
    BenchConfig config;
    config.name = name;
    std::string rest = name;
    if (rest.rfind("infer_", 0) == 0) {
      config.train = false;
      config.batch = 1;
      config.steps = 10;
      rest = rest.substr(6);
    }
    if (rest == "cpu_default" || rest.rfind("cpu_default_", 0) == 0) {
      config.model = CpuDefaultNetwork();
      config.width = rest == "cpu_default" ? 160 : std::stoi(rest.substr(12));
      if (config.train) {
        config.ntxent = true;
        config.batch = 4;
        config.steps = 10;
        config.matches = 1024;
        config.non_matches = 1536;
      }
    } else if (rest.rfind("r18_", 0) == 0 || rest.rfind("r34_", 0) == 0) {
      config.model.backbone = rest[1] == '1' ? Backbone::kResNet18 : Backbone::kResNet34;
      config.model.descriptor_dim = options.dim;
      config.width = std::stoi(rest.substr(4));
      config.matches = options.matches;
      config.non_matches = options.non_matches;
      if (config.train && config.width >= 640) config.steps = 2;
    } else {
      std::fprintf(stderr,
                   "config %s: expected cpu_default, r18_<width>, r34_<width>, or infer_ and one "
                   "of cpu_default_<width>, r18_<width>, r34_<width>\n",
                   name.c_str());
      std::exit(2);
    }
    config.height = config.width * 3 / 4;
    if (options.steps > 0) config.steps = options.steps;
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

// The same loss as bench/pytorch_step_reference.py's ntxent_loss, op for op.
torch::Tensor NtXentLoss(const torch::Tensor& descriptors, int64_t matches, int64_t pool,
                         double temperature = 0.07) {
  const int64_t dim = descriptors.size(1);
  const int64_t pixels = descriptors.size(2) * descriptors.size(3);
  const int64_t pairs = descriptors.size(0) / 2;
  torch::Tensor total = torch::zeros({}, descriptors.options());
  for (int64_t p = 0; p < pairs; ++p) {
    const torch::Tensor flat_a = descriptors[2 * p].reshape({dim, pixels});
    const torch::Tensor flat_b = descriptors[2 * p + 1].reshape({dim, pixels});
    const torch::Tensor a =
        flat_a.index_select(1, torch::randint(pixels, {matches}, torch::kLong)).t();
    const torch::Tensor b =
        flat_b.index_select(1, torch::randint(pixels, {matches}, torch::kLong)).t();
    const torch::Tensor negatives =
        flat_b.index_select(1, torch::randint(pixels, {pool}, torch::kLong));
    const torch::Tensor logits =
        torch::cat({(a * b).sum(1, true), a.mm(negatives)}, 1) / temperature;
    total = total + torch::nn::functional::cross_entropy(
                        logits, torch::zeros({matches}, torch::kLong));
  }
  return total / static_cast<double>(pairs);
}

// Seconds per step: wall clock, and CPU time of the whole process (all threads), which is less
// sensitive to other processes competing for the two cores.
struct StepTime {
  double wall_s = -1;
  double cpu_s = -1;
  void KeepFastest(const StepTime& t) {
    if (t.wall_s > 0 && (wall_s < 0 || t.wall_s < wall_s)) wall_s = t.wall_s;
    if (t.cpu_s > 0 && (cpu_s < 0 || t.cpu_s < cpu_s)) cpu_s = t.cpu_s;
  }
};

double ProcessCpuSeconds() {
  timespec t{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}

StepTime TimeCpp(const BenchConfig& config, Precision precision, const Options& options,
                 double* last_loss) {
  torch::manual_seed(0);
  ModelConfig model_config = config.model;
  model_config.precision = precision;
  DescriptorNet net(model_config);
  net->train(config.train);
  torch::optim::Adam optimizer(net->parameters(),
                               torch::optim::AdamOptions(1e-4).weight_decay(1e-4));
  const torch::Tensor rgb =
      torch::randint(0, 256, {config.batch, config.height, config.width, 3}, torch::kUInt8);
  std::vector<float> host(static_cast<size_t>(config.height) * config.width *
                          config.model.descriptor_dim);
  double elapsed = 0;
  double cpu = 0;
  for (int step = 0; step < options.warmup + config.steps; ++step) {
    const auto start = std::chrono::steady_clock::now();
    const double cpu_start = ProcessCpuSeconds();
    if (config.train) {
      optimizer.zero_grad();
      const torch::Tensor descriptors = net->forward(net->NormalizeImages(rgb));
      torch::Tensor loss =
          config.ntxent ? NtXentLoss(descriptors, config.matches, config.non_matches)
                        : ContrastiveLoss(descriptors, config.matches, config.non_matches);
      loss.backward();
      optimizer.step();
      *last_loss = loss.item<double>();
    } else {
      torch::NoGradGuard no_grad;
      const torch::Tensor descriptors = net->forward(net->NormalizeImages(rgb));
      torch::from_blob(host.data(),
                       {config.height, config.width, config.model.descriptor_dim}, torch::kFloat)
          .copy_(descriptors[0].permute({1, 2, 0}));
      *last_loss = 0;
    }
    const double seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    const double cpu_seconds = ProcessCpuSeconds() - cpu_start;
    if (step >= options.warmup) {
      elapsed += seconds;
      cpu += cpu_seconds;
    }
  }
  return {elapsed / config.steps, cpu / config.steps};
}

// Runs the PyTorch reference for one configuration in both precisions (fp32 first); negative
// times where it failed.
std::vector<StepTime> TimePython(const BenchConfig& config, const Options& options) {
  std::ostringstream command;
  command << options.python << " " << options.script << " --name " << config.name << " --mode "
          << (config.train ? "train" : "infer") << " --backbone "
          << (config.model.backbone == Backbone::kResNet18 ? "resnet18" : "resnet34")
          << " --decoder " << (config.model.decoder == Decoder::kFpn ? "fpn" : "dilated8")
          << " --width " << config.width << " --height " << config.height << " --batch "
          << config.batch << " --loss " << (config.ntxent ? "ntxent" : "contrastive")
          << " --precisions fp32,bf16 --steps " << config.steps << " --warmup " << options.warmup
          << " --threads " << options.threads << " --dim " << config.model.descriptor_dim
          << " --matches " << std::max(1, config.matches) << " --non-matches "
          << std::max(1, config.non_matches) << " 2>&1";
  std::vector<StepTime> times(2);
  FILE* pipe = popen(command.str().c_str(), "r");
  if (pipe == nullptr) return times;
  char line[4096];
  std::string output;
  while (std::fgets(line, sizeof(line), pipe) != nullptr) {
    output += line;
    const char* wall = std::strstr(line, " s_per_step=");
    const char* cpu = std::strstr(line, " cpu_s_per_step=");
    if (std::strncmp(line, "PYTORCH_STEP", 12) == 0 && wall != nullptr && cpu != nullptr) {
      StepTime& time = std::strstr(line, "precision=bf16") != nullptr ? times[1] : times[0];
      time.wall_s = std::atof(wall + std::strlen(" s_per_step="));
      time.cpu_s = std::atof(cpu + std::strlen(" cpu_s_per_step="));
    }
  }
  const int status = pclose(pipe);
  if (status != 0 || times[0].wall_s < 0 || times[1].wall_s < 0) {
    std::fprintf(stderr, "PyTorch reference failed (%s):\n%s\n", command.str().c_str(),
                 output.c_str());
  }
  return times;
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
  if (!with_tcmalloc && options.malloc_policy) don::common::UseCachingMallocPolicy();
  torch::set_num_threads(options.threads);
  std::printf(
      "model_bench: %d threads, %d warm-up step(s), allocator %s (both sides), CPU bf16 %s\n",
      options.threads, options.warmup,
      with_tcmalloc           ? "tcmalloc"
      : options.malloc_policy ? "glibc + caching policy (C++), glibc (PyTorch)"
                              : "glibc defaults",
      don::model::CpuSupportsBf16() ? "yes" : "no (bf16 runs as fp32)");
  std::fflush(stdout);

  std::ostringstream result, cpu_result;
  result << "RESULT";
  bool ok = true;
  for (const BenchConfig& config : ParseConfigs(options)) {
    // Per round: C++ fp32, C++ bf16, PyTorch fp32, PyTorch bf16; the fastest round counts.
    StepTime cpp_fp32, cpp_bf16, torch_fp32, torch_bf16;
    for (int round = 0; round < options.rounds; ++round) {
      double loss_fp32 = 0, loss_bf16 = 0;
      const StepTime f = TimeCpp(config, Precision::kFp32, options, &loss_fp32);
      const StepTime b = TimeCpp(config, Precision::kBf16, options, &loss_bf16);
      std::printf("%s %dx%d batch %d %s, %d steps, round %d\n"
                  "  c++ fp32:   s=%.4f cpu_s=%.4f loss=%.4f\n"
                  "  c++ bf16:   s=%.4f cpu_s=%.4f loss=%.4f\n",
                  config.name.c_str(), config.width, config.height, config.batch,
                  config.train ? "train" : "inference", config.steps, round, f.wall_s, f.cpu_s,
                  loss_fp32, b.wall_s, b.cpu_s, loss_bf16);
      std::fflush(stdout);
      const std::vector<StepTime> r = TimePython(config, options);
      std::printf("  torch fp32: s=%.4f cpu_s=%.4f\n  torch bf16: s=%.4f cpu_s=%.4f\n",
                  r[0].wall_s, r[0].cpu_s, r[1].wall_s, r[1].cpu_s);
      std::fflush(stdout);
      if (r[0].wall_s <= 0 || r[1].wall_s <= 0) ok = false;
      cpp_fp32.KeepFastest(f);
      cpp_bf16.KeepFastest(b);
      torch_fp32.KeepFastest(r[0]);
      torch_bf16.KeepFastest(r[1]);
    }
    const double speedup = cpp_fp32.wall_s / cpp_bf16.wall_s;
    const double vs_best = cpp_bf16.wall_s / torch_bf16.wall_s;
    const double fp32_vs_fp32 = cpp_fp32.wall_s / torch_fp32.wall_s;
    std::printf("%s: c++ bf16 speed-up %.2fx; c++ bf16 / torch bf16+cl %.3f (cpu-time %.3f); "
                "c++ fp32 / torch fp32 %.3f; torch bf16 speed-up %.2fx\n",
                config.name.c_str(), speedup, vs_best, cpp_bf16.cpu_s / torch_bf16.cpu_s,
                fp32_vs_fp32, torch_fp32.wall_s / torch_bf16.wall_s);
    std::fflush(stdout);
    const char* n = config.name.c_str();
    char fields[512];
    std::snprintf(fields, sizeof(fields),
                  " %s_cpp_fp32_s=%.4f %s_cpp_bf16_s=%.4f %s_torch_fp32_s=%.4f "
                  "%s_torch_bf16_s=%.4f %s_bf16_speedup=%.3f %s_vs_torch_best=%.3f "
                  "%s_fp32_vs_torch_fp32=%.3f",
                  n, cpp_fp32.wall_s, n, cpp_bf16.wall_s, n, torch_fp32.wall_s, n,
                  torch_bf16.wall_s, n, speedup, n, vs_best, n, fp32_vs_fp32);
    result << fields;
    // Process-CPU time ratios: on a shared machine (other processes on the cores) the wall
    // clock mostly measures the scheduler; CPU time measures the work.
    std::snprintf(fields, sizeof(fields),
                  " %s_cpu_bf16_speedup=%.3f %s_cpu_vs_torch_best=%.3f "
                  "%s_cpu_fp32_vs_torch_fp32=%.3f",
                  n, cpp_fp32.cpu_s / cpp_bf16.cpu_s, n, cpp_bf16.cpu_s / torch_bf16.cpu_s, n,
                  cpp_fp32.cpu_s / torch_fp32.cpu_s);
    cpu_result << fields;
  }
  result << cpu_result.str();
  std::printf("%s\n", result.str().c_str());
  return ok ? 0 : 1;
}
