#include "core/training/presets.h"

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "core/common/status_macros.h"

namespace don::training {

const std::vector<TrainingPresetInfo>& TrainingPresets() {
  static const auto* presets = new std::vector<TrainingPresetInfo>{
      {"cpu-default",
       "for 2 CPU cores (~17 min): ResNet-18 + FPN decoder, D=16 unit descriptors, pixelwise "
       "NT-Xent; trains on 160x120 crops of 320x240 images and describes whole 320x240 images "
       "(aligned upsampling); 2 pairs per step, 9000 steps",
       false},
      {"cpu-base",
       "a base model to fine-tune from, pretrained once on scans of many objects "
       "(scripts/build_base_model.sh, about 55 min with the scans): cpu-default's network, "
       "loss and crops, 14000 steps, the learning rate halved every 3600; cpu-default then "
       "starts from it (don train --init, SubmitTrainingRequest.initial_model)",
       false},
      {"cpu-160x120",
       "the previous cpu-default (~10 min): the same network on whole 160x120 images, 5000 "
       "steps; the base of the multi-object modes",
       false},
      {"standard-so",
       "the paper's recipe (standard-SO): ResNet-34 dilated stride 8, 640x480, D=3, "
       "contrastive loss with hard-negative scaling, masked sampling, background "
       "randomisation, 3500 steps",
       false},
      {"no-hard-neg", "paper ablation (Fig. 4): standard-so without hard-negative scaling",
       false},
      {"no-masking",
       "paper ablation (Fig. 4): standard-so without mask-based sampling or background "
       "randomisation",
       false},
      {"schmidt",
       "paper ablation (Fig. 4, Schmidt et al. 2017): no masking, no hard-negative scaling, "
       "no background randomisation",
       false},
      {"consistent",
       "class-general mode: the 160x120 network of cpu-default before crops (cpu-160x120), on "
       "single-object within-scene pairs; train on scenes of several instances of a class",
       false},
      {"consistent-aligned",
       "consistent with half the pairs across instances, matched through each scene's "
       "canonical object frame",
       true},
      {"specific",
       "instance-specific mode: cpu-default (crops, 9000 steps) with half the pairs cross-object "
       "(other objects' pixels are non-matches)",
       true},
      {"specific-clutter",
       "cpu-default (crops, 9000 steps) with a third within-scene, a third cross-object and a "
       "third synthetic multi-object pairs (masked objects pasted in)",
       true},
  };
  return *presets;
}

std::vector<std::string> TrainingPresetNames() {
  std::vector<std::string> names;
  for (const TrainingPresetInfo& preset : TrainingPresets()) names.push_back(preset.name);
  return names;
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
    // Chosen for <= 20 minutes on 2 CPU cores (measurements in docs/results.md, issue 29): the
    // 160x120 network below, trained on 160x120 crops of the images at 320x240 (each crop holds
    // the object where it fits), so that a step costs about what a whole 160x120 image costs
    // (+8%) while the descriptors come at twice the resolution; the model then describes whole
    // 320x240 images. Cross-scene on the toy train after 5000 steps: median 3.6 px against
    // 5.5 px at 160x120; crops of 640x480 images lose the object's context (11.7 px at 2500
    // steps against 4.6 px). The learning rate halved every 2400 steps. 9000 steps (about 17
    // minutes at 0.112 s a step) fill the 20-minute budget with room for processing the scans;
    // on the toy train they gave 2.55 px against 2.68 px after 7000 (docs/results.md).
    DON_RETURN_IF_ERROR(ApplyTrainingPreset("cpu-160x120", o));
    o->dataset.image_width = 320;
    o->dataset.image_height = 240;
    o->crop_width = 160;
    o->crop_height = 120;
    o->steps = 9000;
    o->lr_decay_every = 2400;
    // Aligned upsampling (model::Upsampling): with align_corners a pixel's descriptor came
    // from up to 3 px beside it, by an amount that depends on where it sits in the crop, so a
    // match's two pixels, at different places in their crops, were trained on different parts
    // of the object. Toy train, same scans and steps (docs/results.md, "Aligned upsampling"):
    // 2.65 against 3.04 px median after 6000 steps.
    o->model.upsampling = model::Upsampling::kAligned;
  } else if (name == "cpu-base") {
    // Pretraining (issue 29): the same network, so that cpu-default fine-tunes from it; longer,
    // since it sees many objects. Measured in docs/results.md, "A pretrained base".
    DON_RETURN_IF_ERROR(ApplyTrainingPreset("cpu-default", o));
    o->steps = 14000;
    o->lr_decay_every = 3600;
  } else if (name == "cpu-160x120") {
    // The previous cpu-default (issue 4), kept for the multi-object modes, whose figures were
    // measured with it: ResNet-18 with the stride-4 FPN decoder at 160x120 (4x cheaper per step
    // than 320x240), unit descriptors with the pixelwise NT-Xent loss (optimises the best-match
    // search directly), two pairs per step, lr 1e-3. No 180-degree rotation: from scratch it
    // halved within-scene precision after 300 steps (62 px against 31 px median). No local
    // negatives within 2-10 px: they made the loss floor high and precision worse (38 against
    // 31 px).
    *o = paper;
    o->model.backbone = model::Backbone::kResNet18;
    o->model.decoder = model::Decoder::kFpn;
    o->model.descriptor_dim = 16;
    o->model.normalize_descriptors = true;
    o->dataset.image_width = 160;
    o->dataset.image_height = 120;
    o->loss.type = "ntxent";
    o->loss.temperature = 0.07;
    o->loss.ntxent_max_matches = 1024;
    o->loss.local_negatives = 0;
    o->loss.exclusion_radius_px = 3.0;
    o->masked_nonmatches = 1024;
    o->background_nonmatches = 512;
    o->pairs_per_step = 2;
    o->learning_rate = 1e-3;
    o->steps = 5000;
    o->lr_decay_every = 1700;
    o->lr_decay = 0.5;
    o->matches_per_pair = 2000;
    o->rotation_probability = 0.0;
    o->background_randomization_probability = 0.5;
    o->checkpoint_every = 250;
  } else if (name == "consistent-aligned") {
    // consistent, with half the pairs across instances matched through the scenes' canonical
    // object frames (canonical_frame.h): from scratch, nothing else ties one instance's
    // descriptors to another's.
    DON_RETURN_IF_ERROR(ApplyTrainingPreset("consistent", o));
    o->cross_instance_probability = 0.5;
  } else if (name == "consistent" || name == "specific" || name == "specific-clutter") {
    // The paper's multi-object modes (§4.1, §5.3), on the CPU default's network and loss.
    // consistent: single-object within-scene pairs only; trained on scenes of several instances
    //   of a class, the descriptors become consistent across the class. On whole 160x120
    //   images (cpu-160x120): on cpu-default's crops, scenario ii (an unseen shoe) fell from
    //   165 to 22 of 300 trials (docs/results.md, "Scenarios ii and iii").
    // specific: half the pairs cross-object (every pixel of one object is a non-match of every
    //   pixel of another), so objects, even of one class, occupy distinct descriptor regions.
    // specific-clutter: a third within-scene, a third cross-object and a third synthetic
    //   multi-object pairs (the paper's shoe-in-clutter network, appendix).
    // The specific modes train on cpu-default's crops: scenario iii (one sneaker among two other
    //   shoes) 145 -> 196 of 300 trials against 4,000 steps at 160x120.
    DON_RETURN_IF_ERROR(
        ApplyTrainingPreset(name == "consistent" ? "cpu-160x120" : "cpu-default", o));
    if (name == "specific") {
      o->cross_object_probability = 0.5;
    } else if (name == "specific-clutter") {
      o->cross_object_probability = 1.0 / 3.0;
      o->synthetic_multi_object_probability = 1.0 / 3.0;
    }
  } else {
    return absl::InvalidArgumentError(absl::StrCat("unknown preset '", name, "' (known: ",
                                                   absl::StrJoin(TrainingPresetNames(), ", "),
                                                   ")"));
  }
  return absl::OkStatus();
}


}  // namespace don::training
