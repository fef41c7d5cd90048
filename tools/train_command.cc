// `don train`: self-supervised training on processed scenes.

#include <cstdio>
#include <cstdlib>
#include <filesystem>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "core/common/status_macros.h"
#include "core/training/presets.h"
#include "core/training/trainer.h"
#include "tools/commands.h"
#include "tools/flags.h"
#include "tools/progress.h"
#include "yaml-cpp/yaml.h"

namespace don::tools {
namespace fs = std::filesystem;

namespace {

absl::Status TrainFromFlags(const Flags& flags) {
  training::TrainerOptions o;
  DON_RETURN_IF_ERROR(training::ApplyTrainingPreset(flags.String("preset", "cpu-default"), &o));
  // Data-parallel flags first: a bad rank or address fails before any scene is read.
  DON_ASSIGN_OR_RETURN(o.distributed.world_size, flags.Int("world-size", 1, 1, 1024));
  DON_ASSIGN_OR_RETURN(o.distributed.rank, flags.Int("rank", 0, 0, 1023));
  o.distributed.rendezvous = flags.String("rendezvous", "");
  DON_ASSIGN_OR_RETURN(o.distributed.timeout_s,
                       flags.Double("timeout", o.distributed.timeout_s, 0.1, 86400));
  DON_RETURN_IF_ERROR(training::ValidateDistributedOptions(o.distributed));
  DON_ASSIGN_OR_RETURN(o.scenes, SceneList(flags));
  o.output_dir = flags.String("out");
  if (o.output_dir.empty() && o.distributed.rank == 0) {
    return absl::InvalidArgumentError("--out DIR is required");
  }
  DON_ASSIGN_OR_RETURN(o.steps, flags.Int("steps", o.steps, 1, 1000000));
  DON_ASSIGN_OR_RETURN(o.pairs_per_step, flags.Int("pairs-per-step", o.pairs_per_step, 1, 64));
  DON_ASSIGN_OR_RETURN(const int width, flags.Int("width", o.dataset.image_width, 16, 4096));
  training::SetTrainingWidth(width, &o);  // the preset's crop scales with the width
  if (flags.Has("crop")) {
    DON_ASSIGN_OR_RETURN(o.crop_width, flags.Int("crop", o.crop_width, 0, 4096));
    o.crop_height = o.crop_width * 3 / 4;
  }
  DON_ASSIGN_OR_RETURN(o.model.descriptor_dim, flags.Int("dim", o.model.descriptor_dim, 1, 512));
  DON_ASSIGN_OR_RETURN(o.num_threads, flags.Int("threads", 2, 1, 64));
  DON_ASSIGN_OR_RETURN(int seed, flags.Int("seed", 1, 0, 1 << 30));
  o.seed = seed;
  DON_ASSIGN_OR_RETURN(o.learning_rate, flags.Double("lr", o.learning_rate, 1e-7, 1.0));
  DON_ASSIGN_OR_RETURN(o.checkpoint_every, flags.Int("checkpoint-every", o.checkpoint_every, 1, 1000000));
  if (flags.Has("backbone")) {
    DON_ASSIGN_OR_RETURN(o.model.backbone, model::ParseBackbone(flags.String("backbone")));
  }
  if (flags.Has("decoder")) {
    DON_ASSIGN_OR_RETURN(o.model.decoder, model::ParseDecoder(flags.String("decoder")));
  }
  if (flags.Has("upsampling")) {
    DON_ASSIGN_OR_RETURN(o.model.upsampling, model::ParseUpsampling(flags.String("upsampling")));
  }
  if (flags.Has("loss")) o.loss.type = flags.String("loss");
  DON_ASSIGN_OR_RETURN(o.matches_per_pair, flags.Int("matches", o.matches_per_pair, 1, 1000000));
  DON_ASSIGN_OR_RETURN(o.background_randomization_probability,
                       flags.Double("background-randomization",
                                    o.background_randomization_probability, 0.0, 1.0));
  DON_ASSIGN_OR_RETURN(o.loss.temperature, flags.Double("temperature", o.loss.temperature, 1e-4, 10));
  DON_ASSIGN_OR_RETURN(o.rotation_probability,
                       flags.Double("rotation", o.rotation_probability, 0.0, 1.0));
  DON_ASSIGN_OR_RETURN(o.colour_jitter, flags.Double("colour-jitter", o.colour_jitter, 0.0, 1.0));
  DON_ASSIGN_OR_RETURN(o.loss.local_negatives,
                       flags.Int("local-negatives", o.loss.local_negatives, 0, 1024));
  DON_ASSIGN_OR_RETURN(o.loss.local_radius_px,
                       flags.Double("local-radius", o.loss.local_radius_px, 2.5, 1000));
  DON_ASSIGN_OR_RETURN(o.loss.exclusion_radius_px,
                       flags.Double("exclusion-radius", o.loss.exclusion_radius_px, 0.0, 1000));
  DON_ASSIGN_OR_RETURN(o.masked_nonmatches, flags.Int("masked-nonmatches", o.masked_nonmatches, 0, 100000));
  DON_ASSIGN_OR_RETURN(o.background_nonmatches, flags.Int("background-nonmatches", o.background_nonmatches, 0, 100000));
  DON_ASSIGN_OR_RETURN(o.lr_decay_every, flags.Int("lr-decay-every", o.lr_decay_every, 1, 1000000));
  DON_ASSIGN_OR_RETURN(o.lr_decay, flags.Double("lr-decay", o.lr_decay, 0.01, 1.0));
  DON_ASSIGN_OR_RETURN(o.synthetic_pair_probability,
                       flags.Double("synthetic-pairs", o.synthetic_pair_probability, 0.0, 1.0));
  DON_ASSIGN_OR_RETURN(o.cross_object_probability,
                       flags.Double("cross-object", o.cross_object_probability, 0.0, 1.0));
  DON_ASSIGN_OR_RETURN(o.synthetic_multi_object_probability,
                       flags.Double("synthetic-multi-object",
                                    o.synthetic_multi_object_probability, 0.0, 1.0));
  DON_ASSIGN_OR_RETURN(o.cross_object_margin,
                       flags.Double("cross-object-margin", o.cross_object_margin, 1e-3, 100.0));
  DON_ASSIGN_OR_RETURN(o.cross_instance_probability,
                       flags.Double("cross-instance", o.cross_instance_probability, 0.0, 1.0));
  DON_ASSIGN_OR_RETURN(o.cross_instance_max_distance,
                       flags.Double("cross-instance-distance", o.cross_instance_max_distance,
                                    1e-3, 1.0));
  if (flags.Has("scene-labels")) {
    o.dataset.scene_labels = flags.List("scene-labels");
    if (o.dataset.scene_labels.size() != o.scenes.size()) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "--scene-labels gives %d labels for %d scenes; give one per scene, in order",
          o.dataset.scene_labels.size(), o.scenes.size()));
    }
  }
  o.initial_weights = flags.String("init", "");
  o.model.device = flags.String("device", "cpu");
  if (flags.Has("precision")) {
    DON_ASSIGN_OR_RETURN(o.model.precision, model::ParsePrecision(flags.String("precision")));
  }
  // (bf16 on a CPU without bf16 support trains in fp32, with a log line: EffectivePrecision.)
  ProgressBar bar("train");
  DON_ASSIGN_OR_RETURN(
      training::TrainingResult result,
      training::Train(o, [&](const training::TrainingProgress& p) {
        bar.Update(p.step, p.total_steps,
                   absl::StrFormat("steps  loss %.4f  hard-neg %.3f  %.2f steps/s%s", p.loss,
                                   p.hard_negative_rate, p.steps_per_second,
                                   o.cross_object_probability > 0
                                       ? absl::StrFormat("  cross-obj %.4f", p.cross_object_loss)
                                       : std::string())
                       .c_str());
        return true;
      }));
  bar.Finish();
  if (o.distributed.rank == 0) {
    std::printf("model: %s (%d steps, resumed from %d, %.1f s)\n", result.model_path.c_str(),
                result.steps, result.resumed_from_step, result.seconds);
  }
  const double stepped = result.data_seconds + result.network_seconds + result.loss_seconds;
  std::printf("RESULT steps=%d seconds=%.1f final_loss=%.5f seconds_per_step=%.3f "
              "precision=%s data_fraction=%.3f loss_fraction=%.3f network_fraction=%.3f "
              "rank=%d world_size=%d pairs_per_second=%.3f allreduce_seconds_per_step=%.4f "
              "allreduce_bytes=%lld resumed_from=%d parameter_sum=%.6f\n",
              result.steps, result.seconds, result.final_loss,
              result.seconds / std::max(1, result.steps - result.resumed_from_step),
              model::PrecisionName(model::EffectivePrecision(o.model.precision, o.model.device))
                  .c_str(),
              result.data_seconds / std::max(1e-9, stepped),
              result.loss_seconds / std::max(1e-9, stepped),
              result.network_seconds / std::max(1e-9, stepped), o.distributed.rank,
              o.distributed.world_size,
              static_cast<double>(result.steps - result.resumed_from_step) * o.pairs_per_step *
                  o.distributed.world_size / std::max(1e-9, result.seconds),
              result.allreduce_seconds / std::max(1, result.steps - result.resumed_from_step),
              static_cast<long long>(result.allreduce_bytes), result.resumed_from_step,
              result.parameter_sum);
  return absl::OkStatus();
}

}  // namespace

Command TrainCommand() {
  // Defaults are the default preset's: another --preset changes them.
  training::TrainerOptions d;
  if (!training::ApplyTrainingPreset(training::kDefaultTrainingPreset, &d).ok()) {
    std::abort();  // the default preset is in core's table
  }
  return {
      "train", "--scenes A,B | --scenes-root DIR --out DIR",
      "self-supervised training (defaults shown are --preset cpu-default's)",
      WithSceneListFlags(
          {{"out", "DIR", "", "model folder to write (required); an existing checkpoint resumes"},
           {"preset", "P", training::kDefaultTrainingPreset,
            absl::StrCat("training preset: ",
                         absl::StrJoin(training::TrainingPresetNames(), ", "))},
           {"steps", "N", absl::StrCat(d.steps), "training steps"},
           {"pairs-per-step", "N", absl::StrCat(d.pairs_per_step), "image pairs per step, 1..64"},
           {"width", "W", absl::StrCat(d.dataset.image_width),
            "training image width (height = W * 3 / 4)"},
           {"crop", "W", absl::StrCat(d.crop_width),
            "train on W x W*3/4 crops of the images at --width (0: whole images; default: the "
            "preset's, scaled with --width)"},
           {"dim", "D", absl::StrCat(d.model.descriptor_dim), "descriptor dimension, 1..512"},
           {"threads", "N", "2", "CPU threads, 1..64"},
           {"seed", "N", "1", "training seed"},
           {"lr", "X", absl::StrCat(d.learning_rate), "Adam learning rate"},
           {"lr-decay-every", "N", absl::StrCat(d.lr_decay_every),
            "steps between learning-rate decays"},
           {"lr-decay", "X", absl::StrCat(d.lr_decay),
            "learning-rate factor at each decay, 0.01..1"},
           {"checkpoint-every", "N", absl::StrCat(d.checkpoint_every), "steps between checkpoints"},
           {"backbone", "B", model::BackboneName(d.model.backbone), "resnet18 or resnet34"},
           {"decoder", "D", model::DecoderName(d.model.decoder), "dilated8 (the paper's) or fpn"},
           {"upsampling", "U", model::UpsamplingName(d.model.upsampling),
            "corners (align_corners, the paper's) or aligned (the same offset at every pixel)"},
           {"loss", "L", d.loss.type, "contrastive (the paper's) or ntxent"},
           {"matches", "N", absl::StrCat(d.matches_per_pair), "sampled matches per image pair"},
           {"masked-nonmatches", "N", absl::StrCat(d.masked_nonmatches),
            "non-match pool on B's mask"},
           {"background-nonmatches", "N", absl::StrCat(d.background_nonmatches),
            "non-match pool on B's background"},
           {"temperature", "T", absl::StrCat(d.loss.temperature), "ntxent: softmax temperature"},
           {"local-negatives", "N", absl::StrCat(d.loss.local_negatives),
            "ntxent: negatives per match near its true pixel"},
           {"local-radius", "PX", absl::StrCat(d.loss.local_radius_px),
            "ntxent: the local negatives lie 2..PX from the true pixel"},
           {"exclusion-radius", "PX", absl::StrCat(d.loss.exclusion_radius_px),
            "negatives this close to the true match are ignored"},
           {"background-randomization", "P", absl::StrCat(d.background_randomization_probability),
            "probability of a random background, per image"},
           {"rotation", "P", absl::StrCat(d.rotation_probability),
            "probability of a 180-degree rotation, per image"},
           {"colour-jitter", "X", absl::StrCat(d.colour_jitter),
            "max relative colour change (0: off)"},
           {"synthetic-pairs", "P", absl::StrCat(d.synthetic_pair_probability),
            "probability of a pair synthesised by warping one frame"},
           {"cross-object", "P", absl::StrCat(d.cross_object_probability),
            "probability of a cross-object pair (needs scene labels)"},
           {"synthetic-multi-object", "P", absl::StrCat(d.synthetic_multi_object_probability),
            "probability of a pair with another object pasted in (needs scene labels)"},
           {"cross-object-margin", "M", absl::StrCat(d.cross_object_margin),
            "hinge margin of the cross-object non-matches"},
           {"cross-instance", "P", absl::StrCat(d.cross_instance_probability),
            "probability of a cross-instance pair (needs scene labels)"},
           {"cross-instance-distance", "X", absl::StrCat(d.cross_instance_max_distance),
            "cross-instance match distance, normalised box coordinates"},
           {"scene-labels", "A,B", "each scene's scene_info.yaml",
            "the object in each scene, one per scene in order"},
           {"init", "FILE", "none", "start from these weights"},
           {"device", "DEV", "cpu", "cpu, cuda or cuda:N"},
           {"precision", "P", model::PrecisionName(d.model.precision), "bf16 or fp32"},
           {"world-size", "N", "1",
            "data-parallel: processes training together (each runs this command with its --rank; "
            "--pairs-per-step is per process)"},
           {"rank", "R", "0", "data-parallel: this process, 0..N-1 (rank 0 writes --out)"},
           {"rendezvous", "HOST:PORT", "none",
            "data-parallel: rank 0's address; rank 0 listens on PORT"},
           {"timeout", "S", absl::StrCat(d.distributed.timeout_s),
            "data-parallel: seconds the rendezvous and each gradient exchange may wait"}}),
      TrainFromFlags};
}

}  // namespace don::tools
