// donctl grasp reference | references | show | delete | point (proto/don/v1/grasping.proto).

#include <cmath>
#include <filesystem>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "client/context.h"
#include "client/images.h"
#include "client/jobs_common.h"
#include "client/output.h"
#include "opencv2/imgproc.hpp"
#include "proto/don/v1/grasping.grpc.pb.h"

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
      << (r.reference_descriptor().shape_size() > 0 ? r.reference_descriptor().shape(r.reference_descriptor().shape_size() - 1)
                                          : 0)
      << "\n  created: " << FormatTime(r.create_time()) << "\n";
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
  auto stub = v1::GraspingService::NewStub(context.channel());
  auto call = context.NewCall();
  v1::Reference reference;
  grpc::Status status = stub->SetReference(call.get(), request, &reference);
  if (!status.ok()) return context.Fail(status);
  context.Emit(ToValue(reference), [&] { PrintReference(context.out(), reference); });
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

int GraspPoint(Context& context, const ParsedArgs& args) {
  v1::GraspPointRequest request;
  request.set_request_id(args.String("request-id", NewRequestId()));
  request.set_reference(ResourceName("references", args.positionals()[0]));
  request.set_viewpoint_count(static_cast<int>(args.Int("views", 0)));
  request.set_match_threshold(args.Double("threshold", 0));
  request.set_execute(args.Bool("execute"));
  request.set_return_images(args.Has("images"));
  auto stub = v1::GraspingService::NewStub(context.channel());
  auto call = context.NewCall();
  v1::GraspPointResponse response;
  grpc::Status status = stub->GraspPoint(call.get(), request, &response);
  if (!status.ok()) return context.Fail(status);
  std::vector<std::string> images;
  if (args.Has("images")) {
    if (absl::Status written = WriteViews(args.String("images"), response, &images);
        !written.ok()) {
      return context.Fail(written);
    }
  }
  v1::GraspPointResponse summary = response;  // the images are in files
  for (v1::ViewMatch& view : *summary.mutable_views()) view.clear_rgb();
  google::protobuf::Value out = ToValue(summary);
  auto* files = (*out.mutable_struct_value()->mutable_fields())["image_files"].mutable_list_value();
  for (const std::string& path : images) *files->add_values() = StringValue(path);

  context.Emit(out, [&] {
    std::ostream& o = context.out();
    o << OutcomeName(response.outcome()) << "  " << response.reference() << " under "
      << response.model() << absl::StrFormat(", threshold %.4f\n", response.match_threshold());
    if (!response.detail().empty()) o << "  " << response.detail() << "\n";
    Table table({"VIEW", "U", "V", "DISTANCE", "ACCEPTED", "DEPTH", "INLIER", "REPROJ_PX"});
    for (int i = 0; i < response.views_size(); ++i) {
      const v1::ViewMatch& v = response.views(i);
      table.Add({absl::StrCat(i), absl::StrFormat("%.1f", v.u()), absl::StrFormat("%.1f", v.v()),
                 absl::StrFormat("%.4f", v.distance()), v.accepted() ? "yes" : "no",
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
    if (response.has_grasp()) {
      const v1::PlannedGrasp& g = response.grasp();
      o << "  grasp at " << FormatPoint(g.x_wg().translation_m())
        << absl::StrFormat(", width %.4f m, antipodal %.1f deg, %.4f m from the point\n",
                           g.width_m(), g.antipodal_deg(), g.target_distance_m());
    }
    if (response.executed()) {
      const v1::GraspExecution& e = response.execution();
      o << "  executed: " << (e.held() ? "held" : e.contact() ? "contact, not held" : "missed")
        << (e.object_name().empty() ? "" : " " + e.object_name())
        << (e.detail().empty() ? "" : " (" + e.detail() + ")") << "\n";
    }
    o << absl::StrFormat("  latency %.2f s (capture %.2f, matching %.2f, triangulation %.2f, "
                         "planning %.2f, execution %.2f)\n",
                         response.latency().total_s(), response.latency().capture_s(),
                         response.latency().matching_s(), response.latency().triangulation_s(),
                         response.latency().planning_s(), response.latency().execution_s());
    for (const std::string& path : images) o << "  wrote " << path << "\n";
  });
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
      {"model", Kind::kString, "MODEL", "models/ID (required)"},
      {"frame", Kind::kString, "FRAME", "a stored frame, scenes/ID/frames/N"},
      {"image", Kind::kString, "FILE", "or an image file"},
      {"u", Kind::kInt, "U", "pixel column (required)"},
      {"v", Kind::kInt, "V", "pixel row (required)"},
      {"name", Kind::kString, "TEXT", "a label, e.g. \"mug handle\""},
      {"request-id", Kind::kString, "ID", "idempotency key (default: random)"},
  };
  reference.field_flags = {{"model", "--model"}, {"image", "--frame or --image"},
                           {"display_name", "--name"}, {"u", "--u"}, {"v", "--v"}};
  reference.run = SetReference;

  Command references;
  references.group = "grasp";
  references.verb = "references";
  references.summary = "list reference points, newest first";
  references.flags = PageFlags();
  references.flags.push_back({"model", Kind::kString, "MODEL", "only references of this model"});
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
      {"views", Kind::kInt, "N", "viewpoints to visit, 1..16 (default 4)"},
      {"threshold", Kind::kDouble, "X", "match acceptance distance (default: the model's)"},
      {"execute", Kind::kBool, "", "execute the planned grasp"},
      {"images", Kind::kString, "DIR", "write each view with its match marked to DIR"},
      {"request-id", Kind::kString, "ID", "idempotency key (default: random)"},
  };
  point.field_flags = {{"viewpoint_count", "--views"}, {"match_threshold", "--threshold"},
                       {"reference", "REFERENCE"}};
  point.run = GraspPoint;
  return {reference, references, show, remove, point};
}

}  // namespace don::client
