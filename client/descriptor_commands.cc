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

v1::Resolution ResolutionFlag(const ParsedArgs& args) {
  return args.Bool("full-resolution") ? v1::RESOLUTION_INPUT : v1::RESOLUTION_MODEL;
}

// "160x120 descriptors of a 640x480 image (scale 0.25)".
std::string DescribeGeometry(const v1::DescriptorGeometry& g) {
  return absl::StrFormat("%dx%d descriptors of a %dx%d image (scale %.4g)", g.descriptor_width(),
                         g.descriptor_height(), g.image_width(), g.image_height(), g.scale());
}

google::protobuf::Value GeometryValue(const v1::DescriptorGeometry& g) {
  google::protobuf::Value value;
  auto& fields = *value.mutable_struct_value()->mutable_fields();
  fields["image_width"] = NumberValue(g.image_width());
  fields["image_height"] = NumberValue(g.image_height());
  fields["descriptor_width"] = NumberValue(g.descriptor_width());
  fields["descriptor_height"] = NumberValue(g.descriptor_height());
  fields["scale"] = NumberValue(g.scale());
  return value;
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
  request.set_resolution(ResolutionFlag(args));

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
  fields["resolution"] = StringValue(v1::Resolution_Name(response.resolution()));
  fields["geometry"] = GeometryValue(response.geometry());
  context.Emit(out, [&] {
    context.out() << absl::StrFormat(
        "%s: %s, D = %d, of %s (%s)\n", response.model(), DescribeGeometry(response.geometry()),
        dim, DescribeSource(*source, args.String("image")),
        response.resolution() == v1::RESOLUTION_INPUT ? "the image's resolution"
                                                      : "the model's resolution");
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
  request.set_resolution(ResolutionFlag(args));
  if (args.Has("threshold")) {
    const double threshold = args.Double("threshold");
    if (!(threshold > 0)) return context.Fail(kExitUsage, "--threshold must be > 0");
    request.set_match_threshold(threshold);
  }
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

  // The server decides acceptance: the request's threshold, else the model's default (GraspPoint's).
  const double threshold = response.match_threshold();
  const std::string threshold_source =
      args.Has("threshold") ? "--threshold" : "the model's default: 1.5 x its match_threshold";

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
  if (response.has_reference_geometry()) {
    ref_fields["geometry"] = GeometryValue(response.reference_geometry());
  }
  fields["reference"] = ref;
  fields["resolution"] = StringValue(v1::Resolution_Name(response.resolution()));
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
    match_fields["u_subpixel"] = NumberValue(m.u_subpixel());
    match_fields["v_subpixel"] = NumberValue(m.v_subpixel());
    match_fields["distance"] = NumberValue(m.distance());
    match_fields["geometry"] = GeometryValue(m.geometry());
    if (threshold > 0) match_fields["accepted"] = BoolValue(m.accepted());
    *matches->add_values() = match;
  }
  context.Emit(out, [&] {
    context.out() << "reference " << DescribeSource(*reference, args.String("image")) << " ("
                  << pixel->u() << ", " << pixel->v() << ") under " << response.model();
    if (threshold > 0) {
      context.out() << absl::StrFormat(", threshold %.4f (%s)", threshold, threshold_source);
    }
    context.out() << "\n";
    if (response.has_reference_geometry()) {
      context.out() << "  described at " << DescribeGeometry(response.reference_geometry())
                    << "; pixels are the images' own\n";
    }
    Table table(threshold > 0
                    ? std::vector<std::string>{"TARGET", "U", "V", "DISTANCE", "ACCEPTED"}
                    : std::vector<std::string>{"TARGET", "U", "V", "DISTANCE"});
    for (int i = 0; i < response.matches_size(); ++i) {
      const v1::Match& m = response.matches(i);
      std::vector<std::string> row = {target_names[i], absl::StrCat(m.u()), absl::StrCat(m.v()),
                                      absl::StrFormat("%.4f", m.distance())};
      if (threshold > 0) row.push_back(m.accepted() ? "yes" : "no");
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
      {"model", Kind::kString, "MODEL", "", "models/ID (required)"},
      {"frame", Kind::kString, "FRAME", "",
       "a stored frame, scenes/ID/frames/N; this or --image is required"},
      {"image", Kind::kString, "FILE", "none", "or an image file (PNG, JPEG)"},
      {"out", Kind::kString, "PREFIX", "descriptors", "output path without extension"},
      {"visualisation", Kind::kString, "pca|first3", "pca",
       "PCA of the descriptors or their first 3 channels, as RGB"},
      {"full-resolution", Kind::kBool, "", "",
       "run the network on the image as it is (default: resized to the model's training width, as "
       "it was trained; OUT is then at the model's resolution)"},
  };
  compute.field_flags = {{"model", "--model"}, {"image.frame", "--frame"},
                         {"image.image", "--image"}, {"image", "--frame or --image"},
                         {"resolution", "--full-resolution"}};
  compute.run = Compute;

  Command match;
  match.group = "match";
  match.summary =
      "best match of a reference pixel in target images: pixel (in the target's own pixels), "
      "descriptor distance and whether the model's threshold accepts it";
  match.flags = {
      {"model", Kind::kString, "MODEL", "", "models/ID (required)"},
      {"frame", Kind::kString, "FRAME", "",
       "reference image: a stored frame, scenes/ID/frames/N; this or --image is required"},
      {"image", Kind::kString, "FILE", "none", "or a reference image file"},
      {"u", Kind::kInt, "U", "",
       "reference pixel column, in the reference image's pixels (required)"},
      {"v", Kind::kInt, "V", "", "reference pixel row (required)"},
      {"target-frame", Kind::kString, "FRAME", "",
       "target frame; at least one --target-frame or --target-image is required", true},
      {"target-image", Kind::kString, "FILE", "none", "target image file (after the frames)", true},
      {"threshold", Kind::kDouble, "X",
       "1.5 x the model's calibrated match_threshold, as grasp point",
       "accept matches at or below this distance"},
      {"full-resolution", Kind::kBool, "", "",
       "run the network on the images as they are (default: the model's training width); matches "
       "are in each target image's own pixels either way"},
  };
  match.field_flags = {{"model", "--model"},
                       {"reference_pixel.image", "--frame or --image"},
                       {"reference_pixel", "--u/--v"},
                       {"targets", "--target-frame / --target-image"},
                       {"match_threshold", "--threshold"},
                       {"resolution", "--full-resolution"}};
  match.run = Match;
  return {compute, match};
}

}  // namespace don::client
