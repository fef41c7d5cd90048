// donctl scenes collect | import | process | list | get | delete.

#include <chrono>
#include <filesystem>
#include <fstream>
#include <functional>
#include <sstream>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "client/context.h"
#include "client/jobs_common.h"
#include "client/output.h"
#include "core/geometry/rigid_transform.h"
#include "core/scene/scene_log.h"
#include "proto/don/v1/scenes.grpc.pb.h"

namespace don::client {
namespace {

using Kind = FlagSpec::Kind;

std::vector<std::string> Strings(const google::protobuf::RepeatedPtrField<std::string>& values) {
  return {values.begin(), values.end()};
}

int Collect(Context& context, const ParsedArgs& args) {
  v1::CollectScenesRequest request;
  request.set_request_id(args.String("request-id", NewRequestId()));
  for (const std::string& object : args.All("object")) request.add_objects(object);
  if (request.objects().empty()) {
    return context.Fail(kExitUsage, "--object is required (an object library name, e.g. mug)",
                        "repeat --object for several objects");
  }
  request.set_scene_count(static_cast<int>(args.Int("scenes", 0)));
  request.set_objects_per_scene(static_cast<int>(args.Int("objects-per-scene", 0)));
  request.set_deformation(args.Double("deformation", 0));
  request.set_scan_duration_s(args.Double("scan-duration-s", 0));
  request.set_seed(static_cast<uint32_t>(args.Int("seed", 0)));

  auto stub = v1::SceneService::NewStub(context.channel());
  auto call = context.NewCall();
  v1::Job job;
  grpc::Status status = stub->CollectScenes(call.get(), request, &job);
  if (!status.ok()) return context.Fail(status);
  return FinishJob(context, args, "collecting", job, [&](const v1::Job& done) {
    for (const std::string& scene : done.collect_scenes().scenes()) context.out() << scene << "\n";
  });
}

// The bytes of a file; false if it cannot be read.
bool ReadBytes(const std::filesystem::path& path, std::string* bytes) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return false;
  std::stringstream text;
  text << in.rdbuf();
  *bytes = text.str();
  return !in.bad();
}

// The import's progress on stderr: one line redrawn on a terminal, else a line every ~10%.
class ImportProgress {
 public:
  ImportProgress(std::ostream& err, bool terminal, std::string folder, int total)
      : err_(err), terminal_(terminal), folder_(std::move(folder)), total_(total) {}
  void Update(int sent, int64_t bytes, bool last) {
    const int decile = total_ > 0 ? sent * 10 / total_ : 10;
    const auto now = std::chrono::steady_clock::now();
    if (!last && (terminal_ ? now - shown_ < std::chrono::milliseconds(100)
                            : decile == decile_)) {
      return;
    }
    if (last && !terminal_ && sent == shown_sent_) return;  // that line is already out
    shown_ = now;
    decile_ = decile;
    shown_sent_ = sent;
    const std::string line = absl::StrFormat("importing %s: %d/%d frames, %.1f MB", folder_, sent,
                                             total_, static_cast<double>(bytes) / 1e6);
    if (terminal_) {
      err_ << "\r" << line << "\x1b[K" << (last ? "\n" : "") << std::flush;
    } else {
      err_ << line << "\n";
    }
  }

 private:
  std::ostream& err_;
  bool terminal_;
  std::string folder_;
  int total_;
  int decile_ = -1;
  int shown_sent_ = -1;
  std::chrono::steady_clock::time_point shown_{};
};

// Streams a scene folder (DON layout: processed/images/{camera_info.yaml, pose_data.yaml,
// NNNNNN_rgb.png, NNNNNN_depth.png}) to SceneService.ImportScene. The folder is read and
// checked here first (core's scene reader), so a malformed folder is a usage error naming the
// file before anything is sent; the PNG files travel as they are (ENCODING_PNG).
int Import(Context& context, const ParsedArgs& args) {
  namespace fs = std::filesystem;
  const fs::path folder = args.positionals()[0];
  const std::string layout =
      "a scene folder holds processed/images/camera_info.yaml, pose_data.yaml and per frame "
      "NNNNNN_rgb.png (8-bit RGB) and NNNNNN_depth.png (16-bit mm)";
  std::error_code error;
  if (!fs::is_directory(folder, error)) {
    return context.Fail(kExitUsage, absl::StrCat(folder.string(), " is not a folder"), layout);
  }
  const fs::path images = folder / "processed" / "images";
  for (const char* file : {"camera_info.yaml", "pose_data.yaml"}) {
    if (!fs::is_regular_file(images / file, error)) {
      return context.Fail(kExitUsage,
                          absl::StrCat((images / file).string(), " is missing"), layout);
    }
  }
  absl::StatusOr<scene::SceneLog> log = scene::SceneLog::Open(folder);
  if (!log.ok()) {
    return context.Fail(kExitUsage, absl::StrCat("malformed scene folder: ", log.status().message()),
                        layout);
  }
  if (log->frames().empty()) {
    return context.Fail(kExitUsage,
                        absl::StrCat((images / "pose_data.yaml").string(), " lists no frames"),
                        layout);
  }
  const geometry::PinholeCamera& camera = log->camera();
  v1::ImportSceneRequest header;
  header.mutable_header()->set_request_id(args.String("request-id", NewRequestId()));
  v1::CameraIntrinsics* intrinsics = header.mutable_header()->mutable_camera();
  intrinsics->set_width(camera.width());
  intrinsics->set_height(camera.height());
  intrinsics->set_fx(camera.fx());
  intrinsics->set_fy(camera.fy());
  intrinsics->set_cx(camera.cx());
  intrinsics->set_cy(camera.cy());
  if (!camera.distortion().IsZero()) {
    for (double k : camera.distortion().AsArray()) intrinsics->add_distortion(k);
  }

  auto stub = v1::SceneService::NewStub(context.channel());
  auto call = context.NewCall(/*with_deadline=*/false);
  v1::Scene scene;
  std::unique_ptr<grpc::ClientWriter<v1::ImportSceneRequest>> writer =
      stub->ImportScene(call.get(), &scene);
  ImportProgress progress(context.err(), context.err_is_terminal(), folder.string(),
                          static_cast<int>(log->frames().size()));
  bool open = writer->Write(header);
  int sent = 0;
  int64_t bytes = 0;
  for (const scene::FrameRecord& record : log->frames()) {
    if (!open) break;  // the server ended the call; Finish() says why
    // Decoding checks each image's size and type against the camera before it is sent.
    const std::string where = absl::StrCat("frame ", record.index, " (", images.string(), "/");
    absl::StatusOr<cv::Mat> rgb = log->ReadRgb(record.index);
    absl::StatusOr<cv::Mat> depth = rgb.ok() ? log->ReadDepthMm(record.index) : rgb;
    if (!rgb.ok() || !depth.ok()) {
      call->TryCancel();
      writer->Finish();
      const absl::Status bad = rgb.ok() ? depth.status() : rgb.status();
      return context.Fail(kExitUsage,
                          absl::StrCat("malformed scene folder: frame ", record.index, ": ",
                                       bad.message(), "; nothing was imported"),
                          layout);
    }
    v1::ImportSceneRequest message;
    v1::ImportFrame* frame = message.mutable_frame();
    for (auto [image, file] : {std::pair{frame->mutable_rgb(), record.rgb_filename},
                               std::pair{frame->mutable_depth(), record.depth_filename}}) {
      image->set_width(camera.width());
      image->set_height(camera.height());
      image->set_encoding(v1::Image::ENCODING_PNG);
      if (!ReadBytes(images / file, image->mutable_data())) {
        call->TryCancel();
        writer->Finish();
        return context.Fail(kExitUsage, absl::StrCat(where, file, ") cannot be read"), layout);
      }
      bytes += static_cast<int64_t>(image->data().size());
    }
    const std::array<double, 4> q = geometry::QuaternionWxyz(record.X_WC);
    v1::Pose* pose = frame->mutable_x_wc();
    pose->mutable_rotation()->set_w(q[0]);
    pose->mutable_rotation()->set_x(q[1]);
    pose->mutable_rotation()->set_y(q[2]);
    pose->mutable_rotation()->set_z(q[3]);
    const Eigen::Vector3d p = record.X_WC.translation();
    pose->mutable_translation_m()->set_x(p.x());
    pose->mutable_translation_m()->set_y(p.y());
    pose->mutable_translation_m()->set_z(p.z());
    frame->set_timestamp_ns(record.timestamp_ns);
    open = writer->Write(message);
    if (open) progress.Update(++sent, bytes, false);
  }
  if (open) writer->WritesDone();
  grpc::Status status = writer->Finish();
  if (!status.ok()) {
    if (!context.json() && context.err_is_terminal()) context.err() << "\n";  // ends the line
    return context.Fail(status);
  }
  progress.Update(sent, bytes, true);
  context.Emit(ToValue(scene), [&] {
    context.out() << scene.name() << "\n";
    if (!context.json()) {
      context.err() << absl::StrFormat("imported %d frames (%dx%d) as %s; next: `donctl scenes "
                                       "process %s`\n",
                                       scene.frame_count(), scene.camera().width(),
                                       scene.camera().height(), scene.name(), scene.name());
    }
  });
  return kExitOk;
}

int Process(Context& context, const ParsedArgs& args) {
  v1::ProcessSceneRequest request;
  request.set_request_id(args.String("request-id", NewRequestId()));
  request.set_scene(ResourceName("scenes", args.positionals()[0]));
  request.set_voxel_size_mm(args.Double("voxel-size-mm", 0));
  request.set_force(args.Bool("force"));
  for (const auto& [flag, field] :
       {std::pair{"workspace-centre", request.mutable_workspace_centre_w()},
        std::pair{"up", request.mutable_up_w()}}) {
    if (!args.Has(flag)) continue;
    std::vector<double> xyz;
    if (!ParseNumbers(args.String(flag), 3, &xyz)) {
      return context.Fail(kExitUsage, absl::StrCat("--", flag, " \"", args.String(flag),
                                                   "\" must be X,Y,Z in metres (scene frame)"));
    }
    field->set_x(xyz[0]);
    field->set_y(xyz[1]);
    field->set_z(xyz[2]);
  }
  if (!args.Has("workspace-centre")) request.clear_workspace_centre_w();
  if (!args.Has("up")) request.clear_up_w();
  request.set_workspace_radius_m(args.Double("workspace-radius-m", 0));
  auto stub = v1::SceneService::NewStub(context.channel());
  auto call = context.NewCall();
  v1::Job job;
  grpc::Status status = stub->ProcessScene(call.get(), request, &job);
  if (!status.ok()) return context.Fail(status);
  return FinishJob(context, args, "processing", job, [&](const v1::Job& done) {
    const v1::ProcessSceneResult& r = done.process_scene();
    context.out() << absl::StrFormat(
        "%s: %d frames, %d fused, %d objects, %d frames without the object, mesh %d vertices; "
        "workspace centre (%.3f, %.3f, %.3f) m (%s)\n",
        r.scene(), r.frames(), r.frames_fused(), r.objects(), r.frames_with_empty_mask(),
        static_cast<int64_t>(r.mesh_vertices()), r.workspace_centre_w().x(),
        r.workspace_centre_w().y(), r.workspace_centre_w().z(),
        r.workspace_estimated() ? "the scan's gaze point" : "given");
  });
}

int List(Context& context, const ParsedArgs& args) {
  auto stub = v1::SceneService::NewStub(context.channel());
  v1::ListScenesResponse all;
  std::string token = args.String("page-token");
  do {
    v1::ListScenesRequest request;
    request.set_page_size(static_cast<int>(args.Int("page-size", 0)));
    request.set_page_token(token);
    v1::ListScenesResponse page;
    auto call = context.NewCall();
    grpc::Status status = stub->ListScenes(call.get(), request, &page);
    if (!status.ok()) return context.Fail(status);
    for (const v1::Scene& scene : page.scenes()) *all.add_scenes() = scene;
    token = page.next_page_token();
    all.set_next_page_token(token);
  } while (args.Bool("all") && !token.empty());
  context.Emit(ToValue(all), [&] {
    Table table({"NAME", "FRAMES", "OBJECTS", "JOB", "CREATED"});
    for (const v1::Scene& scene : all.scenes()) {
      table.Add({scene.name(), absl::StrCat(scene.frame_count()),
                 absl::StrJoin(Strings(scene.objects()), ","), scene.job().empty() ? "-" : scene.job(),
                 FormatTime(scene.create_time())});
    }
    if (table.size() == 0) {
      context.out() << "no scenes (collect some with `donctl scenes collect --object=NAME`)\n";
    } else {
      table.Print(context.out());
    }
    if (!all.next_page_token().empty()) {
      context.out() << "more: --page-token=" << all.next_page_token() << " (or --all)\n";
    }
  });
  return kExitOk;
}

int Get(Context& context, const ParsedArgs& args) {
  auto stub = v1::SceneService::NewStub(context.channel());
  v1::GetSceneRequest request;
  request.set_name(ResourceName("scenes", args.positionals()[0]));
  v1::Scene scene;
  auto call = context.NewCall();
  grpc::Status status = stub->GetScene(call.get(), request, &scene);
  if (!status.ok()) return context.Fail(status);
  context.Emit(ToValue(scene), [&] {
    std::ostream& out = context.out();
    out << scene.name() << "\n";
    out << "  frames: " << scene.frame_count() << "\n";
    const v1::CameraIntrinsics& c = scene.camera();
    out << absl::StrFormat("  camera: %dx%d  fx %.2f fy %.2f  cx %.2f cy %.2f\n", c.width(),
                           c.height(), c.fx(), c.fy(), c.cx(), c.cy());
    out << "  objects: " << absl::StrJoin(Strings(scene.objects()), ", ") << "\n";
    out << "  masks: " << (scene.has_masks() ? "yes" : "no")
        << "  reconstruction: " << (scene.has_reconstruction() ? "yes" : "no") << "\n";
    if (!scene.job().empty()) out << "  collected by: " << scene.job() << "\n";
    out << "  created: " << FormatTime(scene.create_time()) << "\n";
    out << "  frame names: " << scene.name()
        << "/frames/N (N as `donctl scenes frames` lists; not consecutive)\n";
  });
  return kExitOk;
}

int Delete(Context& context, const ParsedArgs& args) {
  auto stub = v1::SceneService::NewStub(context.channel());
  v1::DeleteSceneRequest request;
  request.set_name(ResourceName("scenes", args.positionals()[0]));
  v1::DeleteSceneResponse response;
  auto call = context.NewCall();
  grpc::Status status = stub->DeleteScene(call.get(), request, &response);
  if (!status.ok()) return context.Fail(status);
  google::protobuf::Value deleted;
  (*deleted.mutable_struct_value()->mutable_fields())["deleted"] = StringValue(request.name());
  context.Emit(deleted, [&] { context.out() << "deleted " << request.name() << "\n"; });
  return kExitOk;
}

int Frames(Context& context, const ParsedArgs& args) {
  auto stub = v1::SceneService::NewStub(context.channel());
  v1::ListSceneFramesRequest request;
  request.set_scene(ResourceName("scenes", args.positionals()[0]));
  v1::ListSceneFramesResponse response;
  auto call = context.NewCall();
  grpc::Status status = stub->ListSceneFrames(call.get(), request, &response);
  if (!status.ok()) return context.Fail(status);
  google::protobuf::Value out;
  auto& fields = *out.mutable_struct_value()->mutable_fields();
  fields["scene"] = StringValue(response.scene());
  auto* frames = fields["frames"].mutable_list_value();
  for (const v1::SceneFrame& frame : response.frames()) {
    google::protobuf::Value value;
    auto& f = *value.mutable_struct_value()->mutable_fields();
    f["index"] = NumberValue(frame.index());
    f["name"] = StringValue(frame.name());
    f["has_rgb"] = BoolValue(frame.has_rgb());
    f["has_depth"] = BoolValue(frame.has_depth());
    f["has_mask"] = BoolValue(frame.has_mask());
    f["has_rendered_depth"] = BoolValue(frame.has_rendered_depth());
    *frames->add_values() = value;
  }
  context.Emit(out, [&] {
    auto yes = [](bool b) { return std::string(b ? "yes" : "no"); };
    Table table({"INDEX", "FRAME", "RGB", "DEPTH", "MASK", "RENDERED"});
    for (const v1::SceneFrame& frame : response.frames()) {
      table.Add({absl::StrCat(frame.index()), frame.name(), yes(frame.has_rgb()),
                 yes(frame.has_depth()), yes(frame.has_mask()), yes(frame.has_rendered_depth())});
    }
    table.Print(context.out());
    context.out() << response.frames_size() << " frames\n";
  });
  return kExitOk;
}

}  // namespace

std::vector<FlagSpec> PageFlags() {
  return {{"page-size", Kind::kInt, "N", "the server's, 50", "results per page, at most 1000"},
          {"page-token", Kind::kString, "TOKEN", "none (the first page)", "continue a listing"},
          {"all", Kind::kBool, "", "", "fetch every page"}};
}

std::vector<Command> SceneCommands() {
  Command collect;
  collect.group = "scenes";
  collect.verb = "collect";
  collect.summary =
      "collect scenes with the robot (a job); waits and prints the new scenes unless --detach";
  collect.flags = {
      {"object", Kind::kString, "NAME", "", "object library name; at least one is required", true},
      {"scenes", Kind::kInt, "N", "1", "arrangements to scan, 1..100"},
      {"objects-per-scene", Kind::kInt, "N", "all", "objects on the table per scene"},
      {"deformation", Kind::kDouble, "X", "0", "0 (rigid) .. 1"},
      {"scan-duration-s", Kind::kDouble, "S", "70", "scan length, 0.1..600 s"},
      {"seed", Kind::kInt, "N", "chosen by the server", "placement seed"},
      {"request-id", Kind::kString, "ID", "random", "idempotency key"},
      {"detach", Kind::kBool, "", "", "print the job and return without waiting"},
  };
  collect.field_flags = {{"objects_per_scene", "--objects-per-scene"},
                         {"objects", "--object"},
                         {"scene_count", "--scenes"},
                         {"deformation", "--deformation"},
                         {"scan_duration_s", "--scan-duration-s"},
                         {"request_id", "--request-id"}};
  collect.run = Collect;

  Command import;
  import.group = "scenes";
  import.verb = "import";
  import.arguments = "FOLDER";
  import.min_positionals = import.max_positionals = 1;
  import.summary =
      "upload a scene captured with your own camera (a DON scene folder: "
      "processed/images/{camera_info.yaml, pose_data.yaml, NNNNNN_rgb.png, NNNNNN_depth.png}); "
      "prints the new scene. Frames are renumbered 0, 1, ... in index order";
  import.flags = {
      {"request-id", Kind::kString, "ID", "random",
       "idempotency key: a retry with the same ID stores the scene once"},
  };
  import.field_flags = {{"header.camera", "FOLDER (processed/images/camera_info.yaml)"},
                        {"frames", "FOLDER (processed/images)"},
                        {"request_id", "--request-id"}};
  import.run = Import;

  Command process;
  process.group = "scenes";
  process.verb = "process";
  process.arguments = "SCENE";
  process.min_positionals = process.max_positionals = 1;
  process.summary =
      "fusion, change-detection masks and rendered depth for a stored scene (a job); waits "
      "unless --detach";
  process.flags = {
      {"voxel-size-mm", Kind::kDouble, "MM", "3", "TSDF voxel, 0.5..50"},
      {"force", Kind::kBool, "", "", "rerun every step even when its outputs are up to date"},
      {"workspace-centre", Kind::kString, "X,Y,Z", "the scan's gaze point",
       "where the object is, metres, the scene's world frame"},
      {"up", Kind::kString, "X,Y,Z", "found from the data",
       "the table's up direction in the scene's world frame"},
      {"workspace-radius-m", Kind::kDouble, "M", "0.55",
       "fusion and the object search stay within this of the centre, 0.05..5"},
      {"request-id", Kind::kString, "ID", "random", "idempotency key"},
      {"detach", Kind::kBool, "", "", "print the job and return without waiting"},
  };
  process.field_flags = {{"voxel_size_mm", "--voxel-size-mm"}, {"scene", "SCENE"},
                         {"workspace_centre_w", "--workspace-centre"}, {"up_w", "--up"},
                         {"workspace_radius_m", "--workspace-radius-m"},
                         {"request_id", "--request-id"}};
  process.run = Process;

  Command list;
  list.group = "scenes";
  list.verb = "list";
  list.summary = "list stored scenes, newest first";
  list.flags = PageFlags();
  list.run = List;

  Command get;
  get.group = "scenes";
  get.verb = "get";
  get.arguments = "SCENE";
  get.min_positionals = get.max_positionals = 1;
  get.summary = "show one scene (frames, camera, masks, reconstruction)";
  get.run = Get;

  Command frames;
  frames.group = "scenes";
  frames.verb = "frames";
  frames.arguments = "SCENE";
  frames.min_positionals = frames.max_positionals = 1;
  frames.summary =
      "list a scene's frames: the index each frame name takes (scenes/ID/frames/INDEX; not "
      "consecutive) and whether it has RGB, depth, a mask and rendered depth";
  frames.field_flags = {{"scene", "SCENE"}};
  frames.run = Frames;

  Command remove;
  remove.group = "scenes";
  remove.verb = "delete";
  remove.arguments = "SCENE";
  remove.min_positionals = remove.max_positionals = 1;
  remove.summary = "delete a scene and its files";
  remove.run = Delete;
  return {collect, import, process, list, get, frames, remove};
}

}  // namespace don::client
