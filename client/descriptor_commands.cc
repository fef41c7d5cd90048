// donctl descriptors compute, donctl match.

#include <filesystem>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "client/context.h"
#include "client/descriptor_image.h"
#include "client/images.h"
#include "client/npy_writer.h"
#include "client/output.h"
#include "proto/don/v1/descriptors.grpc.pb.h"
#include "proto/don/v1/models.grpc.pb.h"

namespace don::client {
namespace {

namespace fs = std::filesystem;
using Kind = FlagSpec::Kind;

absl::Status MakeParent(const fs::path& path) {
  std::error_code error;
  if (path.has_parent_path()) fs::create_directories(path.parent_path(), error);
  if (error) {
    return absl::InternalError(absl::StrCat("cannot create ", path.parent_path().string(), ": ",
                                            error.message()));
  }
  return absl::OkStatus();
}

int Compute(Context& context, const ParsedArgs& args) {
  if (!args.Has("model")) return context.Fail(kExitUsage, "--model is required (models/ID)");
  DescriptorVisualisation method = DescriptorVisualisation::kPca;
  const std::string visualisation = args.String("visualisation", "pca");
  if (visualisation == "first3") {
    method = DescriptorVisualisation::kFirstThree;
  } else if (visualisation != "pca") {
    return context.Fail(kExitUsage, absl::StrCat("--visualisation: \"", visualisation,
                                                 "\" is neither pca nor first3"));
  }
  absl::StatusOr<v1::ImageSource> source =
      MakeImageSource(args.String("frame"), args.String("image"), "frame", "image");
  if (!source.ok()) return context.Fail(source.status());
  v1::ComputeDescriptorsRequest request;
  request.set_model(ResourceName("models", args.String("model")));
  *request.mutable_image() = *source;

  auto stub = v1::DescriptorService::NewStub(context.channel());
  auto call = context.NewCall();
  v1::ComputeDescriptorsResponse response;
  grpc::Status status = stub->ComputeDescriptors(call.get(), request, &response);
  if (!status.ok()) return context.Fail(status);
  const v1::Tensor& tensor = response.descriptors();
  if (tensor.dtype() != v1::DTYPE_FLOAT32 || tensor.shape_size() != 3) {
    return context.Fail(kExitError,
                        absl::StrCat("the server sent a tensor of dtype ",
                                     v1::DType_Name(tensor.dtype()), " with ", tensor.shape_size(),
                                     " dimensions; expected float32 [height, width, D]"));
  }
  const int height = static_cast<int>(tensor.shape(0)), width = static_cast<int>(tensor.shape(1)),
            dim = static_cast<int>(tensor.shape(2));
  const fs::path prefix = args.String("out", "descriptors");
  const fs::path png = prefix.string() + ".png", npy = prefix.string() + ".npy";
  if (absl::Status made = MakeParent(png); !made.ok()) return context.Fail(made);
  absl::StatusOr<cv::Mat> rgb = DescriptorsToRgb(tensor.data(), height, width, dim, method);
  if (!rgb.ok()) return context.Fail(rgb.status());
  if (absl::Status written = WriteRgbPng(png, *rgb); !written.ok()) return context.Fail(written);
  if (absl::Status written = WriteNpyFloat32(npy, tensor.data(), {height, width, dim});
      !written.ok()) {
    return context.Fail(written);
  }

  google::protobuf::Value out;
  auto& fields = *out.mutable_struct_value()->mutable_fields();
  fields["model"] = StringValue(response.model());
  fields["image"] = StringValue(DescribeSource(*source, args.String("image")));
  auto* shape = fields["shape"].mutable_list_value();
  for (int64_t d : tensor.shape()) *shape->add_values() = NumberValue(static_cast<double>(d));
  fields["png"] = StringValue(png.string());
  fields["npy"] = StringValue(npy.string());
  fields["visualisation"] = StringValue(visualisation);
  context.Emit(out, [&] {
    context.out() << absl::StrFormat("%s: %dx%d descriptors, D = %d, of %s\n", response.model(),
                                     width, height, dim,
                                     DescribeSource(*source, args.String("image")));
    context.out() << "  wrote " << png.string() << " ("
                  << (method == DescriptorVisualisation::kPca ? "PCA" : "channels 0-2")
                  << " as RGB)\n";
    context.out() << "  wrote " << npy.string()
                  << absl::StrFormat(" (float32 [%d, %d, %d])\n", height, width, dim);
  });
  return kExitOk;
}

int Match(Context& context, const ParsedArgs& args) {
  if (!args.Has("model")) return context.Fail(kExitUsage, "--model is required (models/ID)");
  if (!args.Has("u") || !args.Has("v")) {
    return context.Fail(kExitUsage, "--u and --v are required (the reference pixel)");
  }
  absl::StatusOr<v1::ImageSource> reference =
      MakeImageSource(args.String("frame"), args.String("image"), "frame", "image");
  if (!reference.ok()) return context.Fail(reference.status());
  v1::FindBestMatchRequest request;
  request.set_model(ResourceName("models", args.String("model")));
  v1::ReferencePixel* pixel = request.mutable_reference_pixel();
  *pixel->mutable_image() = *reference;
  pixel->set_u(static_cast<int>(args.Int("u")));
  pixel->set_v(static_cast<int>(args.Int("v")));
  std::vector<std::string> target_names;
  for (const std::string& frame : args.All("target-frame")) {
    absl::StatusOr<v1::ImageSource> target = MakeImageSource(frame, "", "target-frame", "");
    if (!target.ok()) return context.Fail(target.status());
    target_names.push_back(target->frame());
    *request.add_targets() = *target;
  }
  for (const std::string& file : args.All("target-image")) {
    absl::StatusOr<v1::ImageSource> target = MakeImageSource("", file, "", "target-image");
    if (!target.ok()) return context.Fail(target.status());
    target_names.push_back(file);
    *request.add_targets() = *target;
  }
  if (request.targets().empty()) {
    return context.Fail(kExitUsage,
                        "give at least one --target-frame=scenes/ID/frames/N or "
                        "--target-image=FILE");
  }

  auto stub = v1::DescriptorService::NewStub(context.channel());
  auto call = context.NewCall();
  v1::FindBestMatchResponse response;
  grpc::Status status = stub->FindBestMatch(call.get(), request, &response);
  if (!status.ok()) return context.Fail(status);

  // The acceptance threshold: the flag, else the model's own (if it has metrics).
  double threshold = args.Double("threshold", 0);
  std::string threshold_source = "--threshold";
  if (!args.Has("threshold")) {
    auto models = v1::ModelService::NewStub(context.channel());
    auto model_call = context.NewCall();
    v1::GetModelRequest get;
    get.set_name(request.model());
    v1::Model model;
    if (models->GetModel(model_call.get(), get, &model).ok() && model.has_metrics()) {
      threshold = model.metrics().match_threshold();
      threshold_source = "the model's match_threshold";
    }
  }

  google::protobuf::Value out;
  auto& fields = *out.mutable_struct_value()->mutable_fields();
  fields["model"] = StringValue(response.model());
  google::protobuf::Value ref;
  auto& ref_fields = *ref.mutable_struct_value()->mutable_fields();
  ref_fields["image"] = StringValue(DescribeSource(*reference, args.String("image")));
  ref_fields["u"] = NumberValue(pixel->u());
  ref_fields["v"] = NumberValue(pixel->v());
  auto* descriptor = ref_fields["descriptor"].mutable_list_value();
  for (float x : response.reference_descriptor()) *descriptor->add_values() = NumberValue(x);
  fields["reference"] = ref;
  if (threshold > 0) fields["threshold"] = NumberValue(threshold);
  auto* matches = fields["matches"].mutable_list_value();
  for (int i = 0; i < response.matches_size(); ++i) {
    const v1::Match& m = response.matches(i);
    google::protobuf::Value match;
    auto& match_fields = *match.mutable_struct_value()->mutable_fields();
    match_fields["target"] = StringValue(i < static_cast<int>(target_names.size())
                                             ? target_names[i] : "");
    match_fields["u"] = NumberValue(m.u());
    match_fields["v"] = NumberValue(m.v());
    match_fields["distance"] = NumberValue(m.distance());
    if (threshold > 0) match_fields["accepted"] = BoolValue(m.distance() <= threshold);
    *matches->add_values() = match;
  }
  context.Emit(out, [&] {
    context.out() << "reference " << DescribeSource(*reference, args.String("image")) << " ("
                  << pixel->u() << ", " << pixel->v() << ") under " << response.model();
    if (threshold > 0) {
      context.out() << absl::StrFormat(", threshold %.4f (%s)", threshold, threshold_source);
    }
    context.out() << "\n";
    Table table(threshold > 0
                    ? std::vector<std::string>{"TARGET", "U", "V", "DISTANCE", "ACCEPTED"}
                    : std::vector<std::string>{"TARGET", "U", "V", "DISTANCE"});
    for (int i = 0; i < response.matches_size(); ++i) {
      const v1::Match& m = response.matches(i);
      std::vector<std::string> row = {target_names[i], absl::StrCat(m.u()), absl::StrCat(m.v()),
                                      absl::StrFormat("%.4f", m.distance())};
      if (threshold > 0) row.push_back(m.distance() <= threshold ? "yes" : "no");
      table.Add(row);
    }
    table.Print(context.out());
  });
  return kExitOk;
}

}  // namespace

std::vector<Command> DescriptorCommands() {
  Command compute;
  compute.group = "descriptors";
  compute.verb = "compute";
  compute.summary =
      "compute a descriptor image; writes OUT.png (descriptors as RGB) and OUT.npy (float32 "
      "[height, width, D])";
  compute.flags = {
      {"model", Kind::kString, "MODEL", "models/ID (required)"},
      {"frame", Kind::kString, "FRAME", "a stored frame, scenes/ID/frames/N"},
      {"image", Kind::kString, "FILE", "or an image file (PNG, JPEG)"},
      {"out", Kind::kString, "PREFIX", "output path without extension (default descriptors)"},
      {"visualisation", Kind::kString, "pca|first3",
       "PCA of the descriptors (default) or their first 3 channels, as RGB"},
  };
  compute.field_flags = {{"model", "--model"}, {"image.frame", "--frame"},
                         {"image.image", "--image"}, {"image", "--frame or --image"}};
  compute.run = Compute;

  Command match;
  match.group = "match";
  match.summary =
      "best match of a reference pixel in target images: pixel and descriptor distance each";
  match.flags = {
      {"model", Kind::kString, "MODEL", "models/ID (required)"},
      {"frame", Kind::kString, "FRAME", "reference image: a stored frame, scenes/ID/frames/N"},
      {"image", Kind::kString, "FILE", "or a reference image file"},
      {"u", Kind::kInt, "U", "reference pixel column (required)"},
      {"v", Kind::kInt, "V", "reference pixel row (required)"},
      {"target-frame", Kind::kString, "FRAME", "target frame", true},
      {"target-image", Kind::kString, "FILE", "target image file (after the frames)", true},
      {"threshold", Kind::kDouble, "X",
       "accept matches at or below this distance (default: the model's match_threshold)"},
  };
  match.field_flags = {{"model", "--model"},
                       {"reference_pixel.image", "--frame or --image"},
                       {"reference_pixel", "--u/--v"},
                       {"targets", "--target-frame / --target-image"}};
  match.run = Match;
  return {compute, match};
}

}  // namespace don::client
