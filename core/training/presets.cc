#include "core/training/presets.h"

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"

namespace don::training {

std::vector<std::string> TrainingPresetNames() {
  return {"cpu-default", "standard-so", "no-hard-neg", "no-masking", "schmidt"};
}

absl::Status ApplyTrainingPreset(const std::string& name, TrainerOptions* o) {
  TrainerOptions paper;  // defaults are the paper's standard-SO recipe
  paper.model.backbone = model::Backbone::kResNet34;
  paper.model.descriptor_dim = 3;
  paper.dataset.image_width = 640;
  paper.dataset.image_height = 480;
  if (name == "standard-so" || name == "paper") {
    *o = paper;
  } else if (name == "no-hard-neg") {
    *o = paper;
    o->loss.hard_negative_scaling = false;
  } else if (name == "no-masking") {
    *o = paper;
    o->sample_matches_on_mask = false;
    o->loss.use_background_nonmatches = false;
    o->background_randomization_probability = 0;
  } else if (name == "schmidt") {
    // Schmidt et al. 2017: no masking, no hard-negative scaling, no background randomisation.
    *o = paper;
    o->sample_matches_on_mask = false;
    o->loss.use_background_nonmatches = false;
    o->loss.hard_negative_scaling = false;
    o->background_randomization_probability = 0;
  } else if (name == "cpu-default" || name.empty()) {
    // Chosen for ~20 minutes on 2 CPU cores: ResNet-18 at 320x240, unit descriptors with the
    // pixelwise NT-Xent loss (optimises the best-match search directly), two pairs per step.
    *o = paper;
    o->model.backbone = model::Backbone::kResNet18;
    o->model.decoder = model::Decoder::kFpn;
    o->model.descriptor_dim = 16;
    o->model.normalize_descriptors = true;
    o->dataset.image_width = 320;
    o->dataset.image_height = 240;
    o->loss.type = "ntxent";
    o->loss.temperature = 0.07;
    o->loss.ntxent_max_matches = 1024;
    o->masked_nonmatches = 1024;
    o->background_nonmatches = 512;
    o->pairs_per_step = 2;
    o->learning_rate = 3e-4;
    o->steps = 1500;
    o->lr_decay_every = 300;
    o->lr_decay = 0.7;
    o->matches_per_pair = 2000;
  } else if (name == "specific" || name == "consistent") {
    return absl::UnimplementedError(absl::StrCat(
        "preset '", name, "' needs the multi-object samplers (cross-object loss, synthetic "
        "multi-object scenes), which are not built yet"));
  } else {
    return absl::InvalidArgumentError(absl::StrCat("unknown preset '", name, "' (known: ",
                                                   absl::StrJoin(TrainingPresetNames(), ", "),
                                                   ")"));
  }
  return absl::OkStatus();
}


}  // namespace don::training
