// donctl scenes collect | process | list | get | delete.

#include <functional>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "client/context.h"
#include "client/jobs_common.h"
#include "client/output.h"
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

int Process(Context& context, const ParsedArgs& args) {
  v1::ProcessSceneRequest request;
  request.set_request_id(args.String("request-id", NewRequestId()));
  request.set_scene(ResourceName("scenes", args.positionals()[0]));
  request.set_voxel_size_mm(args.Double("voxel-size-mm", 0));
  request.set_force(args.Bool("force"));
  auto stub = v1::SceneService::NewStub(context.channel());
  auto call = context.NewCall();
  v1::Job job;
  grpc::Status status = stub->ProcessScene(call.get(), request, &job);
  if (!status.ok()) return context.Fail(status);
  return FinishJob(context, args, "processing", job, [&](const v1::Job& done) {
    const v1::ProcessSceneResult& r = done.process_scene();
    context.out() << absl::StrFormat(
        "%s: %d frames, %d fused, %d objects, %d frames without the object, mesh %d vertices\n",
        r.scene(), r.frames(), r.frames_fused(), r.objects(), r.frames_with_empty_mask(),
        static_cast<int64_t>(r.mesh_vertices()));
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
    out << "  frame names: " << scene.name() << "/frames/N\n";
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

}  // namespace

std::vector<FlagSpec> PageFlags() {
  return {{"page-size", Kind::kInt, "N", "results per page (server default 50, at most 1000)"},
          {"page-token", Kind::kString, "TOKEN", "continue a listing"},
          {"all", Kind::kBool, "", "fetch every page"}};
}

std::vector<Command> SceneCommands() {
  Command collect;
  collect.group = "scenes";
  collect.verb = "collect";
  collect.summary =
      "collect scenes with the robot (a job); waits and prints the new scenes unless --detach";
  collect.flags = {
      {"object", Kind::kString, "NAME", "object library name, at least one", true},
      {"scenes", Kind::kInt, "N", "arrangements to scan, 1..100 (default 1)"},
      {"objects-per-scene", Kind::kInt, "N", "objects on the table per scene (default all)"},
      {"deformation", Kind::kDouble, "X", "0 (rigid) .. 1 (default 0)"},
      {"scan-duration-s", Kind::kDouble, "S", "scan length, 0.1..600 s (default 70)"},
      {"seed", Kind::kInt, "N", "placement seed (default: chosen by the server)"},
      {"request-id", Kind::kString, "ID", "idempotency key (default: random)"},
      {"detach", Kind::kBool, "", "print the job and return without waiting"},
  };
  collect.field_flags = {{"objects_per_scene", "--objects-per-scene"},
                         {"objects", "--object"},
                         {"scene_count", "--scenes"},
                         {"deformation", "--deformation"},
                         {"scan_duration_s", "--scan-duration-s"},
                         {"request_id", "--request-id"}};
  collect.run = Collect;

  Command process;
  process.group = "scenes";
  process.verb = "process";
  process.arguments = "SCENE";
  process.min_positionals = process.max_positionals = 1;
  process.summary =
      "fusion, change-detection masks and rendered depth for a stored scene (a job); waits "
      "unless --detach";
  process.flags = {
      {"voxel-size-mm", Kind::kDouble, "MM", "TSDF voxel, 0.5..50 (default 3)"},
      {"force", Kind::kBool, "", "rerun every step even when its outputs are up to date"},
      {"request-id", Kind::kString, "ID", "idempotency key (default: random)"},
      {"detach", Kind::kBool, "", "print the job and return without waiting"},
  };
  process.field_flags = {{"voxel_size_mm", "--voxel-size-mm"}, {"scene", "SCENE"},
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

  Command remove;
  remove.group = "scenes";
  remove.verb = "delete";
  remove.arguments = "SCENE";
  remove.min_positionals = remove.max_positionals = 1;
  remove.summary = "delete a scene and its files";
  remove.run = Delete;
  return {collect, process, list, get, remove};
}

}  // namespace don::client
