// donctl grasp reference | references | show | delete | point (proto/don/v1/grasping.proto).

#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <limits>
#include <optional>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "client/context.h"
#include "client/descriptor_image.h"
#include "client/grasp_pictures.h"
#include "client/images.h"
#include "client/jobs_common.h"
#include "client/output.h"
#include "opencv2/imgcodecs.hpp"
#include "opencv2/imgproc.hpp"
#include "proto/don/v1/descriptors.grpc.pb.h"
#include "proto/don/v1/grasping.grpc.pb.h"
#include "proto/don/v1/models.grpc.pb.h"
#include "proto/don/v1/robot.grpc.pb.h"

namespace don::client {
namespace {

namespace fs = std::filesystem;
using Kind = FlagSpec::Kind;

std::string OutcomeName(v1::GraspPointResponse::Outcome outcome) {
  std::string name = v1::GraspPointResponse::Outcome_Name(outcome);
  const std::string prefix = "OUTCOME_";
  return name.rfind(prefix, 0) == 0 ? name.substr(prefix.size()) : name;
}

std::string FormatPoint(const v1::Vector3& p) {
  return absl::StrFormat("(%.4f, %.4f, %.4f) m", p.x(), p.y(), p.z());
}

void PrintReference(std::ostream& out, const v1::Reference& r) {
  out << r.name() << (r.display_name().empty() ? "" : "  \"" + r.display_name() + "\"") << "\n";
  out << "  pixel (" << r.u() << ", " << r.v() << ") of "
      << (r.frame().empty() ? "an uploaded image" : r.frame()) << " (" << r.image_width() << "x"
      << r.image_height() << ")\n";
  out << "  model: " << r.model() << ", descriptor D = "
      << (r.reference_descriptor().shape_size() > 0
              ? r.reference_descriptor().shape(r.reference_descriptor().shape_size() - 1)
              : 0)
      << "\n  descriptor averaged over "
      << (r.views_averaged() > 1 ? absl::StrCat(r.views_averaged(), " views of the scene")
                                 : absl::StrCat("the reference image alone (",
                                                r.single_view_reason(), ")"))
      << "\n  created: " << FormatTime(r.create_time()) << "\n";
}

absl::Status FromGrpc(const grpc::Status& status) {
  // grpc::StatusCode and absl::StatusCode share their numbering (google.rpc.Code).
  return absl::Status(static_cast<absl::StatusCode>(status.error_code()), status.error_message());
}

/// The model's training width (ModelService.GetModel image_width): GraspPoint and SetReference
/// compute descriptors at this width, so the pictures do too.
absl::StatusOr<int> ModelImageWidth(Context& context, const std::string& model) {
  auto stub = v1::ModelService::NewStub(context.channel());
  auto call = context.NewCall();
  v1::GetModelRequest request;
  request.set_name(model);
  v1::Model response;
  grpc::Status status = stub->GetModel(call.get(), request, &response);
  if (!status.ok()) return FromGrpc(status);
  return response.image_width();
}

/// A descriptor image as the API sends it (height x width x dim float32).
struct DescriptorImage {
  std::string data;
  int height = 0, width = 0, dim = 0;
};

/// The model's descriptors of a BGR image scaled to `model_width` (INTER_AREA, like the
/// server's GraspPoint), computed by the server (DescriptorService.ComputeDescriptors).
absl::StatusOr<DescriptorImage> DescribeAtModelWidth(Context& context, const std::string& model,
                                                     int model_width, const cv::Mat& bgr) {
  cv::Mat scaled = bgr;
  if (model_width > 0 && model_width != bgr.cols) {
    const int height = std::max(
        1, static_cast<int>(std::lround(static_cast<double>(bgr.rows) * model_width / bgr.cols)));
    cv::resize(bgr, scaled, cv::Size(model_width, height), 0, 0,
               model_width < bgr.cols ? cv::INTER_AREA : cv::INTER_LINEAR);
  }
  cv::Mat rgb;
  cv::cvtColor(scaled, rgb, cv::COLOR_BGR2RGB);
  v1::ComputeDescriptorsRequest request;
  request.set_model(model);
  v1::Image* image = request.mutable_image()->mutable_image();
  image->set_width(rgb.cols);
  image->set_height(rgb.rows);
  image->set_encoding(v1::Image::ENCODING_RGB8);
  image->set_data(std::string(reinterpret_cast<const char*>(rgb.data), rgb.total() * 3));
  auto stub = v1::DescriptorService::NewStub(context.channel());
  auto call = context.NewCall();
  v1::ComputeDescriptorsResponse response;
  grpc::Status status = stub->ComputeDescriptors(call.get(), request, &response);
  if (!status.ok()) return FromGrpc(status);
  const v1::Tensor& tensor = response.descriptors();
  if (tensor.dtype() != v1::DTYPE_FLOAT32 || tensor.shape_size() != 3) {
    return absl::InternalError("the server sent descriptors that are not float32 [h, w, D]");
  }
  DescriptorImage result;
  result.height = static_cast<int>(tensor.shape(0));
  result.width = static_cast<int>(tensor.shape(1));
  result.dim = static_cast<int>(tensor.shape(2));
  result.data = tensor.data();
  return result;
}

absl::StatusOr<std::vector<float>> FloatsOf(const v1::Tensor& tensor, const std::string& what) {
  if (tensor.dtype() != v1::DTYPE_FLOAT32 || tensor.data().size() % 4 != 0) {
    return absl::InternalError(absl::StrCat(what, " is not a float32 tensor"));
  }
  std::vector<float> values(tensor.data().size() / 4);
  std::memcpy(values.data(), tensor.data().data(), tensor.data().size());
  return values;
}

/// The descriptor picture of `described` coloured with `colouring`, scaled to `size`.
absl::StatusOr<cv::Mat> ColouredDescriptors(const DescriptorColouring& colouring,
                                            const DescriptorImage& described,
                                            const cv::Size& size) {
  absl::StatusOr<cv::Mat> rgb = ApplyDescriptorColouring(
      colouring, described.data, described.height, described.width, described.dim);
  if (!rgb.ok()) return rgb.status();
  return DescriptorPicture(*rgb, size);
}

/// `donctl grasp reference --save-dir`: reference_rgb.png (the image as it is),
/// reference.png (the picked pixel marked) and reference_descriptors.png (the model's
/// descriptors, coloured by a PCA of this image's descriptors: `grasp point --reference-image`
/// fits the same colouring, so the same point has the same colour in the views).
absl::Status SaveReferencePictures(Context& context, const fs::path& dir,
                                   const v1::Reference& reference,
                                   std::vector<std::string>* written) {
  absl::StatusOr<cv::Mat> bgr = ImageToMat(reference.image());
  if (!bgr.ok()) return bgr.status();
  const cv::Point2d at(reference.u(), reference.v());
  const std::string label = reference.display_name().empty()
                                ? absl::StrFormat("(%d, %d)", reference.u(), reference.v())
                                : reference.display_name();
  const fs::path raw = dir / "reference_rgb.png", marked_path = dir / "reference.png",
                 descriptors_path = dir / "reference_descriptors.png";
  if (absl::Status s = WritePicture(raw, *bgr); !s.ok()) return s;
  cv::Mat marked = bgr->clone();
  MarkPixel(marked, at, cv::Scalar(0, 255, 0), label);
  Caption(marked, absl::StrFormat(
                      "%s: pixel (%d, %d) of %s", reference.name(), reference.u(), reference.v(),
                      reference.frame().empty() ? "an uploaded image" : reference.frame()));
  if (absl::Status s = WritePicture(marked_path, marked); !s.ok()) return s;
  absl::StatusOr<int> width = ModelImageWidth(context, reference.model());
  if (!width.ok()) return width.status();
  absl::StatusOr<DescriptorImage> described =
      DescribeAtModelWidth(context, reference.model(), *width, *bgr);
  if (!described.ok()) return described.status();
  absl::StatusOr<DescriptorColouring> colouring =
      FitDescriptorColouring(described->data, described->height, described->width, described->dim,
                             DescriptorVisualisation::kPca);
  if (!colouring.ok()) return colouring.status();
  absl::StatusOr<cv::Mat> picture = ColouredDescriptors(*colouring, *described, bgr->size());
  if (!picture.ok()) return picture.status();
  MarkPixel(*picture, at, cv::Scalar(255, 255, 255), label);
  Caption(*picture,
          absl::StrFormat("descriptors of the reference under %s (%dx%d, D = %d, PCA)",
                          reference.model(), described->width, described->height, described->dim));
  if (absl::Status s = WritePicture(descriptors_path, *picture); !s.ok()) return s;
  *written = {raw.string(), marked_path.string(), descriptors_path.string()};
  return absl::OkStatus();
}

int SetReference(Context& context, const ParsedArgs& args) {
  if (!args.Has("model")) return context.Fail(kExitUsage, "--model is required (models/ID)");
  if (!args.Has("u") || !args.Has("v")) {
    return context.Fail(kExitUsage, "--u and --v are required (the pixel to grasp)");
  }
  absl::StatusOr<v1::ImageSource> source =
      MakeImageSource(args.String("frame"), args.String("image"), "frame", "image");
  if (!source.ok()) return context.Fail(source.status());
  v1::SetReferenceRequest request;
  request.set_request_id(args.String("request-id", NewRequestId()));
  request.set_model(ResourceName("models", args.String("model")));
  *request.mutable_image() = *source;
  request.set_u(static_cast<int>(args.Int("u")));
  request.set_v(static_cast<int>(args.Int("v")));
  request.set_display_name(args.String("name"));
  request.set_max_views(static_cast<int>(args.Int("max-views", 0)));
  request.set_return_image(args.Has("save-dir"));
  auto stub = v1::GraspingService::NewStub(context.channel());
  auto call = context.NewCall();
  v1::Reference reference;
  grpc::Status status = stub->SetReference(call.get(), request, &reference);
  if (!status.ok()) return context.Fail(status);
  std::vector<std::string> pictures;
  if (args.Has("save-dir")) {
    if (absl::Status saved =
            SaveReferencePictures(context, args.String("save-dir"), reference, &pictures);
        !saved.ok()) {
      return context.Fail(saved);
    }
  }
  reference.clear_image();  // in the files
  google::protobuf::Value out = ToValue(reference);
  if (!pictures.empty()) {
    auto* files =
        (*out.mutable_struct_value()->mutable_fields())["image_files"].mutable_list_value();
    for (const std::string& path : pictures) *files->add_values() = StringValue(path);
  }
  context.Emit(out, [&] {
    PrintReference(context.out(), reference);
    for (const std::string& path : pictures) context.out() << "  wrote " << path << "\n";
  });
  return kExitOk;
}

int ListReferences(Context& context, const ParsedArgs& args) {
  auto stub = v1::GraspingService::NewStub(context.channel());
  v1::ListReferencesResponse all;
  std::string token = args.String("page-token");
  do {
    v1::ListReferencesRequest request;
    request.set_page_size(static_cast<int>(args.Int("page-size", 0)));
    request.set_page_token(token);
    if (args.Has("model")) request.set_model(ResourceName("models", args.String("model")));
    v1::ListReferencesResponse page;
    auto call = context.NewCall();
    grpc::Status status = stub->ListReferences(call.get(), request, &page);
    if (!status.ok()) return context.Fail(status);
    for (const v1::Reference& r : page.references()) *all.add_references() = r;
    token = page.next_page_token();
    all.set_next_page_token(token);
  } while (args.Bool("all") && !token.empty());
  context.Emit(ToValue(all), [&] {
    Table table({"NAME", "MODEL", "PIXEL", "IMAGE", "LABEL"});
    for (const v1::Reference& r : all.references()) {
      table.Add({r.name(), r.model(), absl::StrCat("(", r.u(), ", ", r.v(), ")"),
                 r.frame().empty() ? "uploaded" : r.frame(), r.display_name()});
    }
    if (table.size() == 0) {
      context.out() << "no references (set one with `donctl grasp reference`)\n";
    } else {
      table.Print(context.out());
    }
  });
  return kExitOk;
}

int ShowReference(Context& context, const ParsedArgs& args) {
  auto stub = v1::GraspingService::NewStub(context.channel());
  v1::GetReferenceRequest request;
  request.set_name(ResourceName("references", args.positionals()[0]));
  auto call = context.NewCall();
  v1::Reference reference;
  grpc::Status status = stub->GetReference(call.get(), request, &reference);
  if (!status.ok()) return context.Fail(status);
  context.Emit(ToValue(reference), [&] { PrintReference(context.out(), reference); });
  return kExitOk;
}

int DeleteReference(Context& context, const ParsedArgs& args) {
  auto stub = v1::GraspingService::NewStub(context.channel());
  v1::DeleteReferenceRequest request;
  request.set_name(ResourceName("references", args.positionals()[0]));
  auto call = context.NewCall();
  v1::DeleteReferenceResponse response;
  grpc::Status status = stub->DeleteReference(call.get(), request, &response);
  if (!status.ok()) return context.Fail(status);
  google::protobuf::Value deleted;
  (*deleted.mutable_struct_value()->mutable_fields())["deleted"] = StringValue(request.name());
  context.Emit(deleted, [&] { context.out() << "deleted " << request.name() << "\n"; });
  return kExitOk;
}

/// Writes each returned view image with its best match marked (green accepted, red not).
absl::Status WriteViews(const fs::path& dir, const v1::GraspPointResponse& response,
                        std::vector<std::string>* written) {
  std::error_code error;
  fs::create_directories(dir, error);
  if (error) return absl::InternalError(absl::StrCat("cannot create ", dir.string()));
  for (int i = 0; i < response.views_size(); ++i) {
    const v1::ViewMatch& view = response.views(i);
    if (view.rgb().data().empty()) continue;
    absl::StatusOr<cv::Mat> bgr = ImageToMat(view.rgb());
    if (!bgr.ok()) return bgr.status();
    const cv::Scalar colour = view.accepted() ? cv::Scalar(0, 255, 0) : cv::Scalar(0, 0, 255);
    const cv::Point at(static_cast<int>(std::lround(view.u())),
                       static_cast<int>(std::lround(view.v())));
    const int radius = std::max(3, bgr->cols / 60);
    cv::circle(*bgr, at, radius, colour, std::max(1, radius / 3));
    cv::drawMarker(*bgr, at, colour, cv::MARKER_CROSS, radius * 3, 1);
    v1::Image marked;
    cv::Mat rgb;
    cv::cvtColor(*bgr, rgb, cv::COLOR_BGR2RGB);
    const fs::path path = dir / absl::StrFormat("view_%02d.png", i);
    if (absl::Status status = WriteRgbPng(path, rgb); !status.ok()) return status;
    written->push_back(path.string());
  }
  return absl::OkStatus();
}

/// The view whose match the grasp relies on most: the accepted inlier with the smallest
/// descriptor distance, else the view with the smallest distance.
int ChosenView(const v1::GraspPointResponse& response) {
  int best = -1;
  for (int pass = 0; pass < 2 && best < 0; ++pass) {
    for (int i = 0; i < response.views_size(); ++i) {
      const v1::ViewMatch& view = response.views(i);
      if (pass == 0 && !(view.accepted() && view.inlier())) continue;
      if (best < 0 || view.distance() < response.views(best).distance()) best = i;
    }
  }
  return best;
}

std::string TrialSummary(const v1::GraspPointResponse& response) {
  std::string text = OutcomeName(response.outcome());
  if (response.executed()) {
    const v1::GraspExecution& e = response.execution();
    absl::StrAppend(&text, e.held() ? ", held" : e.contact() ? ", contact, not held" : ", missed");
  }
  if (response.has_simulated_trial()) {
    const v1::SimulatedTrialResult& t = response.simulated_trial();
    if (t.has_grasp_error_m()) {
      absl::StrAppend(
          &text, absl::StrFormat(", grasp %.1f mm from the true point", 1000 * t.grasp_error_m()));
    }
    absl::StrAppend(&text, t.success() ? ": SUCCESS" : ": failed",
                    t.tight_success() ? " (within 10 mm)" : "",
                    t.wrong_object() ? " (held another object)" : "");
  }
  return text;
}

/// `donctl grasp point --save-dir`: per view view_NN.png (the image, its best match marked:
/// green accepted, red not), view_NN_heatmap.png (the match heatmap of the reference
/// descriptor) and view_NN_descriptors.png (the view's descriptors, coloured like the
/// reference's when `reference_image` is given, else by a PCA of view 0), and grasp.png (the
/// plan drawn into the chosen view).
absl::Status SaveGraspPictures(Context& context, const fs::path& dir,
                               const v1::GraspPointResponse& response,
                               const std::string& reference_image,
                               std::vector<std::string>* written) {
  auto grasping = v1::GraspingService::NewStub(context.channel());
  v1::GetReferenceRequest get;
  get.set_name(response.reference());
  v1::Reference reference;
  auto call = context.NewCall();
  if (grpc::Status s = grasping->GetReference(call.get(), get, &reference); !s.ok()) {
    return FromGrpc(s);
  }
  absl::StatusOr<std::vector<float>> descriptor =
      FloatsOf(reference.reference_descriptor(), "reference_descriptor");
  if (!descriptor.ok()) return descriptor.status();
  auto robot = v1::RobotService::NewStub(context.channel());
  v1::RobotStatus robot_status;
  auto robot_call = context.NewCall();
  if (grpc::Status s =
          robot->GetStatus(robot_call.get(), v1::GetRobotStatusRequest(), &robot_status);
      !s.ok()) {
    return FromGrpc(s);
  }
  absl::StatusOr<int> width = ModelImageWidth(context, response.model());
  if (!width.ok()) return width.status();

  std::optional<DescriptorColouring> colouring;
  if (!reference_image.empty()) {
    const cv::Mat bgr = cv::imread(reference_image, cv::IMREAD_COLOR);
    if (bgr.empty()) {
      return absl::NotFoundError(absl::StrCat("--reference-image: cannot read ", reference_image));
    }
    absl::StatusOr<DescriptorImage> described =
        DescribeAtModelWidth(context, response.model(), *width, bgr);
    if (!described.ok()) return described.status();
    absl::StatusOr<DescriptorColouring> fitted =
        FitDescriptorColouring(described->data, described->height, described->width, described->dim,
                               DescriptorVisualisation::kPca);
    if (!fitted.ok()) return fitted.status();
    colouring = *fitted;
  }
  const int chosen = ChosenView(response);
  for (int i = 0; i < response.views_size(); ++i) {
    const v1::ViewMatch& view = response.views(i);
    if (view.rgb().data().empty()) continue;
    absl::StatusOr<cv::Mat> bgr = ImageToMat(view.rgb());
    if (!bgr.ok()) return bgr.status();
    const cv::Point2d at(view.u(), view.v());
    const cv::Scalar colour = view.accepted() ? cv::Scalar(0, 255, 0) : cv::Scalar(0, 0, 255);
    const std::string match_text =
        absl::StrFormat("view %d: best match (%.0f, %.0f), distance %.3f %s threshold %.3f%s", i,
                        view.u(), view.v(), view.distance(), view.accepted() ? "<=" : ">",
                        response.match_threshold(), view.inlier() ? ", inlier" : "");

    cv::Mat marked = bgr->clone();
    MarkPixel(marked, at, colour, view.accepted() ? "match" : "rejected");
    if (view.voted() && cv::norm(cv::Point2d(view.voted_u(), view.voted_v()) - at) > 2) {
      MarkPixel(marked, cv::Point2d(view.voted_u(), view.voted_v()), cv::Scalar(255, 128, 0),
                "voted");
    }
    Caption(marked, match_text);
    const fs::path view_path = dir / absl::StrFormat("view_%02d.png", i);
    if (absl::Status s = WritePicture(view_path, marked); !s.ok()) return s;
    written->push_back(view_path.string());

    absl::StatusOr<DescriptorImage> described =
        DescribeAtModelWidth(context, response.model(), *width, *bgr);
    if (!described.ok()) return described.status();
    absl::StatusOr<cv::Mat> heatmap =
        MatchHeatmap(*bgr, described->data, described->height, described->width, described->dim,
                     *descriptor, response.match_threshold());
    if (!heatmap.ok()) return heatmap.status();
    cv::drawMarker(
        *heatmap,
        cv::Point(static_cast<int>(std::lround(at.x)), static_cast<int>(std::lround(at.y))), colour,
        cv::MARKER_TILTED_CROSS, std::max(6, heatmap->cols / 40), 1, cv::LINE_AA);
    Caption(*heatmap, absl::StrFormat("view %d: match heatmap exp(-(d - best)^2 / 2s^2), s = "
                                      "threshold/6 = %.3f\nbest distance %.3f (x)",
                                      i, response.match_threshold() / 6, view.distance()));
    const fs::path heatmap_path = dir / absl::StrFormat("view_%02d_heatmap.png", i);
    if (absl::Status s = WritePicture(heatmap_path, *heatmap); !s.ok()) return s;
    written->push_back(heatmap_path.string());

    if (!colouring) {
      absl::StatusOr<DescriptorColouring> fitted =
          FitDescriptorColouring(described->data, described->height, described->width,
                                 described->dim, DescriptorVisualisation::kPca);
      if (!fitted.ok()) return fitted.status();
      colouring = *fitted;
    }
    absl::StatusOr<cv::Mat> picture = ColouredDescriptors(*colouring, *described, bgr->size());
    if (!picture.ok()) return picture.status();
    MarkPixel(*picture, at, cv::Scalar(255, 255, 255));
    Caption(*picture, absl::StrFormat(
                          "view %d: descriptors (%dx%d, D = %d), coloured %s", i, described->width,
                          described->height, described->dim,
                          reference_image.empty() ? "by a PCA of view 0" : "like the reference's"));
    const fs::path descriptors_path = dir / absl::StrFormat("view_%02d_descriptors.png", i);
    if (absl::Status s = WritePicture(descriptors_path, *picture); !s.ok()) return s;
    written->push_back(descriptors_path.string());

    if (i == chosen) {
      cv::Mat grasp = bgr->clone();
      DrawGrasp(grasp, response, i, robot_status.camera());
      Caption(grasp, absl::StrFormat("view %d: %s\ncyan located point, magenta finger contacts, "
                                     "white approach%s",
                                     i, TrialSummary(response),
                                     response.has_simulated_trial() ? ", green true point" : ""));
      const fs::path grasp_path = dir / "grasp.png";
      if (absl::Status s = WritePicture(grasp_path, grasp); !s.ok()) return s;
      written->push_back(grasp_path.string());
    }
  }
  return absl::OkStatus();
}

// The request of `donctl grasp point`; INVALID_ARGUMENT for flags that cannot be sent.
absl::StatusOr<v1::GraspPointRequest> GraspPointRequestFromArgs(const ParsedArgs& args) {
  v1::GraspPointRequest request;
  request.set_request_id(args.String("request-id", NewRequestId()));
  request.set_reference(ResourceName("references", args.positionals()[0]));
  request.set_viewpoint_count(static_cast<int>(args.Int("views", 0)));
  request.set_match_threshold(args.Double("threshold", 0));
  request.set_min_agreeing_views(static_cast<int>(args.Int("min-agreeing-views", 0)));
  request.set_execute(args.Bool("execute"));
  // Ranges are the server's (core's); its messages name the field, mapped to the flag.
  request.set_max_attempts(static_cast<int>(
      std::clamp<int64_t>(args.Int("max-attempts", 0), std::numeric_limits<int32_t>::min(),
                          std::numeric_limits<int32_t>::max())));
  request.set_retry_rescan(args.Bool("retry-rescan"));
  request.set_alternative_points(static_cast<int>(
      std::clamp<int64_t>(args.Int("alternative-points", 0), std::numeric_limits<int32_t>::min(),
                          std::numeric_limits<int32_t>::max())));
  request.set_return_images(args.Has("images") || args.Has("save-dir"));
  if (args.Bool("sim-trial") || args.Has("sim-seed") || args.Has("sim-deformation") ||
      args.Has("sim-keypoint") || args.Has("sim-trial-object") || args.Has("sim-distractors")) {
    v1::SimulatedTrial* trial = request.mutable_simulated_trial();
    const int64_t seed = args.Int("sim-seed", 0);
    if (seed < 0 || seed > 0xffffffffLL) {
      return absl::InvalidArgumentError(
          absl::StrCat("--sim-seed is ", seed, "; it must be 0..2^32-1"));
    }
    trial->set_seed(static_cast<uint32_t>(seed));
    trial->set_deformation(args.Double("sim-deformation", 0.6));
    trial->set_keypoint(args.String("sim-keypoint", ""));
    trial->set_trial_object(args.String("sim-trial-object", ""));
    for (const absl::string_view name :
         absl::StrSplit(args.String("sim-distractors", ""), ',', absl::SkipEmpty())) {
      trial->add_distractors(std::string(name));
    }
  }
  request.set_search_min_height_m(args.Double("search-min-height-mm", 0) / 1000.0);
  if (args.Bool("look-closer") || args.Has("look-closer-mode")) {
    v1::LookCloser* closer = request.mutable_look_closer();
    closer->set_enabled(true);
    const std::string mode = args.String("look-closer-mode", "replace");
    if (mode == "replace") {
      closer->set_mode(v1::LookCloser::MODE_REPLACE);
    } else if (mode == "mean") {
      closer->set_mode(v1::LookCloser::MODE_MEAN);
    } else if (mode == "locate") {
      closer->set_mode(v1::LookCloser::MODE_LOCATE_ONLY);
    } else {
      return absl::InvalidArgumentError(
          absl::StrCat("--look-closer-mode is '", mode, "'; it must be replace, mean or locate"));
    }
  }
  if (args.Has("reference-image") && !args.Has("save-dir")) {
    return absl::InvalidArgumentError(
        "--reference-image colours the pictures of --save-dir; give --save-dir too");
  }
  return request;
}

// The text form of a GraspPoint response (`images`: the files written).
void PrintGraspPoint(std::ostream& o, const v1::GraspPointResponse& response,
                     const std::vector<std::string>& images) {
  o << OutcomeName(response.outcome()) << "  " << response.reference() << " under "
    << response.model() << absl::StrFormat(", threshold %.4f\n", response.match_threshold());
  if (!response.detail().empty()) o << "  " << response.detail() << "\n";
  Table table({"VIEW", "U", "V", "DISTANCE", "ACCEPTED", "VOTED", "DEPTH", "INLIER", "REPROJ_PX"});
  for (int i = 0; i < response.views_size(); ++i) {
    const v1::ViewMatch& v = response.views(i);
    table.Add({absl::StrCat(i), absl::StrFormat("%.1f", v.u()), absl::StrFormat("%.1f", v.v()),
               absl::StrFormat("%.4f", v.distance()), v.accepted() ? "yes" : "no",
               v.voted() ? absl::StrFormat("(%.1f, %.1f)", v.voted_u(), v.voted_v()) : "-",
               v.has_depth() ? FormatPoint(v.p_w_depth())
                             : (v.depth_detail().empty() ? "-" : v.depth_detail()),
               v.inlier() ? "yes" : "no",
               v.inlier() ? absl::StrFormat("%.2f", v.reprojection_error_px()) : "-"});
  }
  table.Print(o);
  if (response.has_point()) {
    o << "  point p_W " << FormatPoint(response.point().p_w())
      << absl::StrFormat(" (std %.4f m, %d inlier / %d outlier views)\n",
                         response.point().std_dev_m(), response.point().inlier_views(),
                         response.point().outlier_views());
  }
  if (response.has_closer()) {
    const v1::CloserView& c = response.closer();
    o << "  closer look: match "
      << absl::StrFormat("(%.1f, %.1f), distance %.4f", c.u(), c.v(), c.distance())
      << (c.has_depth() ? ", depth point " + FormatPoint(c.p_w_depth()) : "")
      << (c.used() ? "; moved the point from " + FormatPoint(c.p_w_before())
                   : "; point not moved" + (c.detail().empty() ? "" : " (" + c.detail() + ")"))
      << "\n";
  }
  if (response.has_grasp()) {
    const v1::PlannedGrasp& g = response.grasp();
    o << "  grasp at " << FormatPoint(g.x_wg().translation_m())
      << absl::StrFormat(", width %.4f m, antipodal %.1f deg, %.4f m from the point\n", g.width_m(),
                         g.antipodal_deg(), g.target_distance_m());
  }
  if (response.executed()) {
    const v1::GraspExecution& e = response.execution();
    o << "  executed: "
      << (e.held()      ? "held"
          : e.contact() ? "contact, not held"
                        : "missed")
      << (e.object_name().empty() ? "" : " " + e.object_name())
      << (e.detail().empty() ? "" : " (" + e.detail() + ")") << "\n";
  }
  for (const v1::PointWithoutGrasp& p : response.points_without_grasp()) {
    o << "  no grasp at " << FormatPoint(p.p_w()) << ": " << p.detail() << "\n";
  }
  if (response.attempts_size() > 1 || !response.retry_detail().empty()) {
    o << "  attempts: " << response.attempts_size();
    if (response.rescans() > 0) {
      o << absl::StrFormat(" (%d rescans, %.2f s)", response.rescans(),
                           response.latency().rescan_s());
    }
    o << "\n";
    for (const v1::GraspAttempt& a : response.attempts()) {
      const v1::GraspExecution& e = a.execution();
      o << "    " << (a.scan() > 0 ? absl::StrCat("rescan ", a.scan(), " ") : "") << "candidate "
        << a.candidate() << " at " << FormatPoint(a.x_wg().translation_m()) << ": "
        << (e.held()      ? "held"
            : e.contact() ? "contact, not held"
                          : "missed")
        << (e.detail().empty() ? "" : " (" + e.detail() + ")") << "\n";
    }
    if (!response.retry_detail().empty()) {
      o << "    stopped: " << response.retry_detail() << "\n";
    }
  }
  if (response.has_simulated_trial()) {
    const v1::SimulatedTrialResult& t = response.simulated_trial();
    o << "  simulated trial (seed " << t.seed() << "): " << t.object() << "\n"
      << "    clicked point now at " << FormatPoint(t.p_w_true());
    if (t.has_point_error_m()) {
      o << absl::StrFormat(", located %.1f mm from it", 1000 * t.point_error_m());
    }
    if (t.has_grasp_error_m()) {
      o << absl::StrFormat(", grasp %.1f mm from it", 1000 * t.grasp_error_m());
    }
    if (t.wrong_object()) o << ", held another object";
    o << (t.success() ? absl::StrFormat(
                            ": SUCCESS (held, within %.0f mm%s)\n", 1000 * t.success_radius_m(),
                            t.tight_success()
                                ? absl::StrFormat(" and %.0f mm", 1000 * t.tight_success_radius_m())
                                : "")
                      : absl::StrFormat(": failed (success: held and within %.0f mm)\n",
                                        1000 * t.success_radius_m()));
  }
  o << absl::StrFormat(
      "  latency %.2f s (capture %.2f, inference %.2f, matching %.2f, "
      "triangulation %.2f, planning %.2f, execution %.2f)\n",
      response.latency().total_s(), response.latency().capture_s(),
      response.latency().inference_s(), response.latency().matching_s(),
      response.latency().triangulation_s(), response.latency().planning_s(),
      response.latency().execution_s());
  for (const std::string& path : images) o << "  wrote " << path << "\n";
}

int GraspPoint(Context& context, const ParsedArgs& args) {
  absl::StatusOr<v1::GraspPointRequest> request = GraspPointRequestFromArgs(args);
  if (!request.ok()) return context.Fail(kExitUsage, std::string(request.status().message()));
  auto stub = v1::GraspingService::NewStub(context.channel());
  auto call = context.NewCall();
  v1::GraspPointResponse response;
  grpc::Status status = stub->GraspPoint(call.get(), *request, &response);
  if (!status.ok()) return context.Fail(status);
  std::vector<std::string> images;
  if (args.Has("images")) {
    if (absl::Status written = WriteViews(args.String("images"), response, &images);
        !written.ok()) {
      return context.Fail(written);
    }
  }
  if (args.Has("save-dir")) {
    if (absl::Status written = SaveGraspPictures(context, args.String("save-dir"), response,
                                                 args.String("reference-image"), &images);
        !written.ok()) {
      return context.Fail(written);
    }
  }
  v1::GraspPointResponse summary = response;  // the images are in files
  for (v1::ViewMatch& view : *summary.mutable_views()) view.clear_rgb();
  google::protobuf::Value out = ToValue(summary);
  auto* files = (*out.mutable_struct_value()->mutable_fields())["image_files"].mutable_list_value();
  for (const std::string& path : images) *files->add_values() = StringValue(path);

  context.Emit(out, [&] { PrintGraspPoint(context.out(), response, images); });
  if (response.outcome() != v1::GraspPointResponse::OUTCOME_MATCH_FOUND) return kExitNoResult;
  if (response.executed() && !response.execution().held()) return kExitNoResult;
  return kExitOk;
}

}  // namespace

std::vector<Command> GraspCommands() {
  Command reference;
  reference.group = "grasp";
  reference.verb = "reference";
  reference.summary = "store a reference point: one pixel of one image under a model";
  reference.flags = {
      {"model", Kind::kString, "MODEL", "", "models/ID (required)"},
      {"frame", Kind::kString, "FRAME", "",
       "a stored frame, scenes/ID/frames/N; this or --image is required"},
      {"image", Kind::kString, "FILE", "none", "or an image file"},
      {"u", Kind::kInt, "U", "", "pixel column (required)"},
      {"v", Kind::kInt, "V", "", "pixel row (required)"},
      {"name", Kind::kString, "TEXT", "none", "a label, e.g. \"mug handle\""},
      {"max-views", Kind::kInt, "N", "8",
       "average the pixel's descriptor over up to N frames of a processed scene that see its "
       "point (1: the image alone), 1..64"},
      {"save-dir", Kind::kString, "DIR", "none",
       "write reference.png (the pixel marked), reference_rgb.png and reference_descriptors.png to "
       "DIR"},
      {"request-id", Kind::kString, "ID", "random", "idempotency key"},
  };
  reference.field_flags = {{"model", "--model"},
                           {"image", "--frame or --image"},
                           {"display_name", "--name"},
                           {"max_views", "--max-views"},
                           {"u", "--u"},
                           {"v", "--v"}};
  reference.run = SetReference;

  Command references;
  references.group = "grasp";
  references.verb = "references";
  references.summary = "list reference points, newest first";
  references.flags = PageFlags();
  references.flags.push_back(
      {"model", Kind::kString, "MODEL", "every model", "only references of this model"});
  references.run = ListReferences;

  Command show;
  show.group = "grasp";
  show.verb = "show";
  show.arguments = "REFERENCE";
  show.min_positionals = show.max_positionals = 1;
  show.summary = "show one reference point";
  show.run = ShowReference;

  Command remove;
  remove.group = "grasp";
  remove.verb = "delete";
  remove.arguments = "REFERENCE";
  remove.min_positionals = remove.max_positionals = 1;
  remove.summary = "delete a reference point";
  remove.run = DeleteReference;

  Command point;
  point.group = "grasp";
  point.verb = "point";
  point.arguments = "REFERENCE";
  point.min_positionals = point.max_positionals = 1;
  point.summary =
      "locate the reference point with the robot's camera and plan (--execute: and run) a grasp; "
      "exit 5 when no grasp";
  point.flags = {
      {"views", Kind::kInt, "N", "4", "viewpoints to visit, 1..16"},
      {"threshold", Kind::kDouble, "X", "1.5x the model's calibrated threshold, as `don grasp`",
       "match acceptance distance"},
      {"min-agreeing-views", Kind::kInt, "N", "2",
       "the point counts as found only when this many views' matches agree (1 accepts a lone "
       "match)"},
      {"execute", Kind::kBool, "", "", "execute the planned grasp"},
      {"images", Kind::kString, "DIR", "none", "write each view with its match marked to DIR"},
      {"save-dir", Kind::kString, "DIR", "none",
       "write per view the match, its heatmap and descriptor pictures, and grasp.png (the plan "
       "drawn into the best view), to DIR"},
      {"reference-image", Kind::kString, "FILE", "none",
       "with --save-dir: colour the descriptor pictures like this reference image's "
       "(reference_rgb.png of `grasp reference --save-dir`)"},
      {"sim-trial", Kind::kBool, "", "",
       "simulation only: place the reference's object anew (pose, deformation, light) first, and "
       "score the result with ground truth"},
      {"sim-seed", Kind::kInt, "N", "chosen by the server",
       "with --sim-trial: its seed; seed S is trial k of `don grasp --seed S-k`"},
      {"sim-deformation", Kind::kDouble, "X", "0.6", "with --sim-trial: deformation 0..1"},
      {"sim-keypoint", Kind::kString, "NAME", "none",
       "with --sim-trial: aim at this keypoint of the placed object, as `don grasp "
       "--reference-keypoint`"},
      {"sim-trial-object", Kind::kString, "NAME", "none",
       "with --sim-trial: place this object instead of the reference's (needs --sim-keypoint), "
       "as `don grasp --trial-objects`"},
      {"sim-distractors", Kind::kString, "A,B", "none",
       "with --sim-trial: place these objects beside the target, as `don grasp --distractors`"},
      {"search-min-height-mm", Kind::kDouble, "MM", "0 (every pixel)",
       "search matches only among pixels this far above the table"},
      {"look-closer", Kind::kBool, "", "",
       "once located, look again from 0.40 m and move the point to the close view's match (off by "
       "default: measured, it helps only a point the views locate poorly)"},
      {"look-closer-mode", Kind::kString, "MODE", "replace",
       "with --look-closer: replace, mean (of the two points) or locate (report the close view "
       "only)"},
      {"max-attempts", Kind::kInt, "N", "1 (no retry)",
       "with --execute: when a grasp does not hold, try the plan's next distinct grasp, up to N "
       "grasps in all, 1..20"},
      {"retry-rescan", Kind::kBool, "", "",
       "with --max-attempts: search and plan again before each retry, so a retry follows an object "
       "the failed grasp pushed (use it on a real robot)"},
      {"alternative-points", Kind::kInt, "N", "1",
       "where no grasp fits the located point, plan at up to N next points the views agree on "
       "(-1: none; 1..8)"},
      {"request-id", Kind::kString, "ID", "random", "idempotency key"},
  };
  point.field_flags = {{"viewpoint_count", "--views"},
                       {"alternative_points", "--alternative-points"},
                       {"match_threshold", "--threshold"},
                       {"max_attempts", "--max-attempts"},
                       {"retry_rescan", "--retry-rescan"},
                       {"min_agreeing_views", "--min-agreeing-views"},
                       {"look_closer", "--look-closer"},
                       {"reference", "REFERENCE"},
                       {"simulated_trial.deformation", "--sim-deformation"},
                       {"simulated_trial.keypoint", "--sim-keypoint"},
                       {"simulated_trial.trial_object", "--sim-trial-object"},
                       {"simulated_trial.distractors", "--sim-distractors"},
                       {"search_min_height_m", "--search-min-height-mm"},
                       {"simulated_trial", "--sim-trial"}};
  point.run = GraspPoint;
  return {reference, references, show, remove, point};
}

}  // namespace don::client
