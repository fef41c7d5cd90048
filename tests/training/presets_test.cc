#include "core/training/presets.h"

#include "gtest/gtest.h"

namespace don::training {
namespace {

TEST(TrainingPresetsTest, CpuDefaultIsTheCpuRecipe) {
  TrainerOptions o;
  ASSERT_TRUE(ApplyTrainingPreset("cpu-default", &o).ok());
  EXPECT_EQ(o.model.backbone, model::Backbone::kResNet18);
  EXPECT_EQ(o.model.decoder, model::Decoder::kFpn);
  EXPECT_EQ(o.model.descriptor_dim, 16);
  EXPECT_TRUE(o.model.normalize_descriptors);
  // Crops of 160x120 from images at 320x240 (issue 29): the cost per step of 160x120, the
  // descriptors at 320x240.
  EXPECT_EQ(o.dataset.image_width, 320);
  EXPECT_EQ(o.dataset.image_height, 240);
  EXPECT_EQ(o.crop_width, 160);
  EXPECT_EQ(o.crop_height, 120);
  EXPECT_EQ(o.steps, 9000);
  EXPECT_EQ(o.rotation_probability, 0.0);
  EXPECT_EQ(o.loss.local_negatives, 0);
  EXPECT_EQ(o.loss.type, "ntxent");
  EXPECT_EQ(o.pairs_per_step, 2);
  // Every pixel reads its features at the same offset wherever it sits in a crop.
  EXPECT_EQ(o.model.upsampling, model::Upsampling::kAligned);
  TrainerOptions empty_name;
  ASSERT_TRUE(ApplyTrainingPreset("", &empty_name).ok());
  EXPECT_EQ(empty_name.model.decoder, model::Decoder::kFpn);
  EXPECT_EQ(empty_name.crop_width, 160);
  // The previous default: the same network and loss on whole 160x120 images.
  TrainerOptions previous;
  ASSERT_TRUE(ApplyTrainingPreset("cpu-160x120", &previous).ok());
  EXPECT_EQ(previous.dataset.image_width, 160);
  EXPECT_EQ(previous.crop_width, 0);
  EXPECT_EQ(previous.steps, 5000);
  EXPECT_EQ(previous.model.upsampling, model::Upsampling::kCorners);
  EXPECT_EQ(previous.model.descriptor_dim, o.model.descriptor_dim);
  EXPECT_EQ(previous.loss.type, o.loss.type);
}

TEST(TrainingPresetsTest, TheTrainingWidthScalesTheCrop) {
  TrainerOptions o;
  ASSERT_TRUE(ApplyTrainingPreset("cpu-default", &o).ok());
  SetTrainingWidth(64, &o);
  EXPECT_EQ(o.dataset.image_width, 64);
  EXPECT_EQ(o.dataset.image_height, 48);
  EXPECT_EQ(o.crop_width, 32);  // half the width, as 160 of 320
  EXPECT_EQ(o.crop_height, 24);
  SetTrainingWidth(640, &o);
  EXPECT_EQ(o.crop_width, 320);
  EXPECT_EQ(o.crop_height, 240);
  SetTrainingWidth(24, &o);  // a 12x9 crop would be under 16 px: whole images
  EXPECT_EQ(o.dataset.image_width, 24);
  EXPECT_EQ(o.crop_width, 0);
  EXPECT_EQ(o.crop_height, 0);
  TrainerOptions previous;
  ASSERT_TRUE(ApplyTrainingPreset("cpu-160x120", &previous).ok());
  SetTrainingWidth(320, &previous);
  EXPECT_EQ(previous.dataset.image_height, 240);
  EXPECT_EQ(previous.crop_width, 0);
}

TEST(TrainingPresetsTest, StandardSoIsThePapersRecipeAndAblationsDifferByOneTrick) {
  TrainerOptions o;
  ASSERT_TRUE(ApplyTrainingPreset("standard-so", &o).ok());
  const TrainerOptions defaults;
  EXPECT_EQ(o.model.backbone, model::Backbone::kResNet34);
  EXPECT_EQ(o.model.decoder, model::Decoder::kDilated8);
  EXPECT_EQ(o.model.descriptor_dim, 3);
  EXPECT_FALSE(o.model.normalize_descriptors);
  EXPECT_EQ(o.dataset.image_width, 640);
  EXPECT_EQ(o.loss.type, "contrastive");
  EXPECT_TRUE(o.loss.hard_negative_scaling);
  EXPECT_EQ(o.steps, 3500);
  EXPECT_DOUBLE_EQ(o.learning_rate, 1e-4);
  EXPECT_EQ(o.masked_nonmatches + o.background_nonmatches, 150);
  TrainerOptions no_hard_neg;
  ASSERT_TRUE(ApplyTrainingPreset("no-hard-neg", &no_hard_neg).ok());
  EXPECT_FALSE(no_hard_neg.loss.hard_negative_scaling);
  EXPECT_TRUE(no_hard_neg.sample_matches_on_mask);
  TrainerOptions schmidt;
  ASSERT_TRUE(ApplyTrainingPreset("schmidt", &schmidt).ok());
  EXPECT_FALSE(schmidt.loss.hard_negative_scaling);
  EXPECT_FALSE(schmidt.sample_matches_on_mask);
  EXPECT_EQ(schmidt.background_randomization_probability, 0);
}

TEST(TrainingPresetsTest, MultiObjectModesSetTheirPairMixes) {
  TrainerOptions consistent, specific, clutter, cpu;
  ASSERT_TRUE(ApplyTrainingPreset("cpu-default", &cpu).ok());
  ASSERT_TRUE(ApplyTrainingPreset("consistent", &consistent).ok());
  ASSERT_TRUE(ApplyTrainingPreset("specific", &specific).ok());
  ASSERT_TRUE(ApplyTrainingPreset("specific-clutter", &clutter).ok());
  EXPECT_EQ(consistent.cross_object_probability, 0);
  EXPECT_EQ(consistent.synthetic_multi_object_probability, 0);
  EXPECT_EQ(consistent.model.descriptor_dim, cpu.model.descriptor_dim);
  // consistent keeps the whole 160x120 images; the specific modes train on cpu-default's crops.
  EXPECT_EQ(consistent.dataset.image_width, 160);
  EXPECT_EQ(consistent.crop_width, 0);
  for (const TrainerOptions* o : {&specific, &clutter}) {
    EXPECT_EQ(o->dataset.image_width, cpu.dataset.image_width);
    EXPECT_EQ(o->crop_width, cpu.crop_width);
    EXPECT_EQ(o->steps, cpu.steps);
  }
  EXPECT_EQ(specific.cross_object_probability, 0.5);
  EXPECT_EQ(specific.synthetic_multi_object_probability, 0);
  EXPECT_NEAR(clutter.cross_object_probability, 1.0 / 3.0, 1e-12);
  EXPECT_NEAR(clutter.synthetic_multi_object_probability, 1.0 / 3.0, 1e-12);
  TrainerOptions aligned;
  ASSERT_TRUE(ApplyTrainingPreset("consistent-aligned", &aligned).ok());
  EXPECT_EQ(aligned.cross_instance_probability, 0.5);
  EXPECT_EQ(aligned.cross_object_probability, 0);
  EXPECT_EQ(consistent.cross_instance_probability, 0);
  for (const std::string& name : TrainingPresetNames()) {
    TrainerOptions o;
    EXPECT_TRUE(ApplyTrainingPreset(name, &o).ok()) << name;
    o.scenes = {"x"};
    o.output_dir = "y";
    EXPECT_TRUE(ValidateTrainerOptions(o).ok()) << name;
  }
}

TEST(TrainingPresetsTest, TheTableDescribesEveryPresetAndFlagsTheLabelledOnes) {
  const std::vector<TrainingPresetInfo>& presets = TrainingPresets();
  ASSERT_EQ(presets.size(), TrainingPresetNames().size());
  EXPECT_EQ(presets.front().name, kDefaultTrainingPreset);
  for (const TrainingPresetInfo& preset : presets) {
    EXPECT_FALSE(preset.description.empty()) << preset.name;
    TrainerOptions o;
    ASSERT_TRUE(ApplyTrainingPreset(preset.name, &o).ok()) << preset.name;
    // Labels are needed exactly where pairs across scenes of different objects are drawn.
    EXPECT_EQ(preset.needs_scene_labels,
              o.cross_object_probability + o.synthetic_multi_object_probability +
                      o.cross_instance_probability > 0)
        << preset.name;
  }
}

TEST(TrainingPresetsTest, UnknownPresetsAreClearErrors) {
  TrainerOptions o;
  const absl::Status status = ApplyTrainingPreset("schmidt-ish", &o);
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(status.message().find("preset"), std::string::npos);
  EXPECT_NE(status.message().find("standard-so"), std::string::npos);
}

}  // namespace
}  // namespace don::training
