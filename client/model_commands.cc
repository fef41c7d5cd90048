// donctl models list | show | delete.

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "client/context.h"
#include "client/output.h"
#include "proto/don/v1/models.grpc.pb.h"

namespace don::client {
namespace {

int ListModels(Context& context, const ParsedArgs& args) {
  auto stub = v1::ModelService::NewStub(context.channel());
  v1::ListModelsResponse all;
  std::string token = args.String("page-token");
  do {
    v1::ListModelsRequest request;
    request.set_page_size(static_cast<int>(args.Int("page-size", 0)));
    request.set_page_token(token);
    v1::ListModelsResponse page;
    auto call = context.NewCall();
    grpc::Status status = stub->ListModels(call.get(), request, &page);
    if (!status.ok()) return context.Fail(status);
    for (const v1::Model& model : page.models()) *all.add_models() = model;
    token = page.next_page_token();
    all.set_next_page_token(token);
  } while (args.Bool("all") && !token.empty());
  context.Emit(ToValue(all), [&] {
    Table table({"NAME", "BACKBONE", "D", "IMAGE", "STEPS", "LOSS", "SCENES", "CREATED"});
    for (const v1::Model& m : all.models()) {
      table.Add({m.name(), m.backbone(), absl::StrCat(m.descriptor_dim()),
                 absl::StrCat(m.image_width(), "x", m.image_height()), absl::StrCat(m.steps()),
                 absl::StrFormat("%.4f", m.final_loss()), absl::StrCat(m.scenes_size()),
                 FormatTime(m.create_time())});
    }
    if (table.size() == 0) {
      context.out() << "no models (train one with `donctl train --scene=scenes/ID`)\n";
    } else {
      table.Print(context.out());
    }
    if (!all.next_page_token().empty()) {
      context.out() << "more: --page-token=" << all.next_page_token() << " (or --all)\n";
    }
  });
  return kExitOk;
}

int ShowModel(Context& context, const ParsedArgs& args) {
  auto stub = v1::ModelService::NewStub(context.channel());
  v1::GetModelRequest request;
  request.set_name(ResourceName("models", args.positionals()[0]));
  v1::Model m;
  auto call = context.NewCall();
  grpc::Status status = stub->GetModel(call.get(), request, &m);
  if (!status.ok()) return context.Fail(status);
  context.Emit(ToValue(m), [&] {
    std::ostream& out = context.out();
    out << m.name() << "\n";
    out << absl::StrFormat("  network: %s, D = %d%s, trained at %dx%d\n", m.backbone(),
                           m.descriptor_dim(), m.normalize_descriptors() ? " (unit length)" : "",
                           m.image_width(), m.image_height());
    out << absl::StrFormat("  training: preset %s, %d steps, final loss %.4f, by %s\n",
                           m.preset().empty() ? "-" : m.preset(), m.steps(), m.final_loss(),
                           m.job().empty() ? "-" : m.job());
    out << "  scenes: " << absl::StrJoin(m.scenes(), " ") << "\n";
    if (m.has_metrics()) {
      const v1::ModelMetrics& x = m.metrics();
      out << absl::StrFormat(
          "  descriptor distances (%d samples): matches p50 %.4f p95 %.4f, non-matches p05 %.4f "
          "p50 %.4f\n  match threshold: %.4f\n",
          x.samples(), x.match_distance_p50(), x.match_distance_p95(),
          x.nonmatch_distance_p05(), x.nonmatch_distance_p50(), x.match_threshold());
    } else {
      out << "  metrics: none\n";
    }
    out << "  size: " << m.size_bytes() << " bytes, created " << FormatTime(m.create_time())
        << "\n";
  });
  return kExitOk;
}

int DeleteModel(Context& context, const ParsedArgs& args) {
  auto stub = v1::ModelService::NewStub(context.channel());
  v1::DeleteModelRequest request;
  request.set_name(ResourceName("models", args.positionals()[0]));
  v1::DeleteModelResponse response;
  auto call = context.NewCall();
  grpc::Status status = stub->DeleteModel(call.get(), request, &response);
  if (!status.ok()) return context.Fail(status);
  google::protobuf::Value deleted;
  (*deleted.mutable_struct_value()->mutable_fields())["deleted"] = StringValue(request.name());
  context.Emit(deleted, [&] { context.out() << "deleted " << request.name() << "\n"; });
  return kExitOk;
}

}  // namespace

std::vector<Command> ModelCommands() {
  Command list;
  list.group = "models";
  list.verb = "list";
  list.summary = "list trained models, newest first";
  list.flags = PageFlags();
  list.run = ListModels;

  Command show;
  show.group = "models";
  show.verb = "show";
  show.arguments = "MODEL";
  show.min_positionals = show.max_positionals = 1;
  show.summary = "show a model: network, lineage, descriptor-distance metrics";
  show.run = ShowModel;

  Command remove;
  remove.group = "models";
  remove.verb = "delete";
  remove.arguments = "MODEL";
  remove.min_positionals = remove.max_positionals = 1;
  remove.summary = "delete a model and its files";
  remove.run = DeleteModel;
  return {list, show, remove};
}

}  // namespace don::client
