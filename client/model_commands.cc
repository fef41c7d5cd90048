// donctl models list | show | delete | label | unlabel.

#include "absl/strings/numbers.h"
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
    request.set_model_name(args.String("model-name"));
    v1::ListModelsResponse page;
    auto call = context.NewCall();
    grpc::Status status = stub->ListModels(call.get(), request, &page);
    if (!status.ok()) return context.Fail(status);
    for (const v1::Model& model : page.models()) *all.add_models() = model;
    token = page.next_page_token();
    all.set_next_page_token(token);
  } while (args.Bool("all") && !token.empty());
  context.Emit(ToValue(all), [&] {
    Table table({"NAME", "MODEL NAME", "VERSION", "LABELS", "READY", "BACKBONE", "D", "IMAGE",
                 "STEPS", "LOSS", "SCENES", "CREATED"});
    for (const v1::Model& m : all.models()) {
      table.Add({m.name(), m.model_name().empty() ? "-" : m.model_name(),
                 m.version() > 0 ? absl::StrCat(m.version()) : "-",
                 m.labels().empty() ? "-" : absl::StrJoin(m.labels(), ","),
                 m.ready() ? "yes" : "no", m.backbone(), absl::StrCat(m.descriptor_dim()),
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
    if (!m.model_name().empty()) {
      out << absl::StrFormat("  version: models/%s/versions/%d, labels: %s\n", m.model_name(),
                             m.version(),
                             m.labels().empty() ? "none" : absl::StrJoin(m.labels(), ", "));
    }
    out << "  ready: " << (m.ready() ? "yes" : "no")
        << (m.loaded() ? " (in the server's memory)" : "") << "\n";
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

int LabelModel(Context& context, const ParsedArgs& args) {
  const std::vector<std::string>& positionals = args.positionals();
  v1::SetModelLabelRequest request;
  request.set_model_name(positionals[0]);
  request.set_label(positionals[1]);
  int64_t version = 0;
  if (!absl::SimpleAtoi(positionals[2], &version) || version < 1) {
    return context.Fail(kExitUsage,
                        absl::StrCat("VERSION \"", positionals[2], "\" is not a version number"),
                        "versions are 1, 2, ...; `donctl models list --model-name=NAME` lists them");
  }
  request.set_version(version);
  if (args.Has("expected-version")) {
    const int64_t expected = args.Int("expected-version");
    if (expected < 0) {
      return context.Fail(kExitUsage,
                          absl::StrCat("--expected-version ", expected, " is not a version"),
                          "0: the label must not exist yet; N >= 1: it points at version N");
    }
    request.set_expected_version(expected);
  }
  auto stub = v1::ModelService::NewStub(context.channel());
  v1::Model m;
  auto call = context.NewCall();
  grpc::Status status = stub->SetModelLabel(call.get(), request, &m);
  if (!status.ok()) return context.Fail(status);
  context.Emit(ToValue(m), [&] {
    context.out() << absl::StrFormat("models/%s@%s -> models/%s/versions/%d (%s)\n",
                                     request.model_name(), request.label(), m.model_name(),
                                     m.version(), m.name());
  });
  return kExitOk;
}

int UnlabelModel(Context& context, const ParsedArgs& args) {
  v1::DeleteModelLabelRequest request;
  request.set_model_name(args.positionals()[0]);
  request.set_label(args.positionals()[1]);
  auto stub = v1::ModelService::NewStub(context.channel());
  v1::DeleteModelLabelResponse response;
  auto call = context.NewCall();
  grpc::Status status = stub->DeleteModelLabel(call.get(), request, &response);
  if (!status.ok()) return context.Fail(status);
  const std::string name = absl::StrCat("models/", request.model_name(), "@", request.label());
  google::protobuf::Value deleted;
  (*deleted.mutable_struct_value()->mutable_fields())["deleted"] = StringValue(name);
  context.Emit(deleted, [&] { context.out() << "deleted label " << name << "\n"; });
  return kExitOk;
}

}  // namespace

std::vector<Command> ModelCommands() {
  Command list;
  list.group = "models";
  list.verb = "list";
  list.summary = "list trained models, newest first";
  list.flags = PageFlags();
  list.flags.push_back({"model-name", FlagSpec::Kind::kString, "NAME", "every model",
                        "only the versions of this model name"});
  list.run = ListModels;

  Command show;
  show.group = "models";
  show.verb = "show";
  show.arguments = "MODEL";
  show.min_positionals = show.max_positionals = 1;
  show.summary =
      "show a model (ID, NAME, NAME@LABEL or NAME/versions/N): version, labels, readiness, "
      "network, lineage, descriptor-distance metrics";
  show.run = ShowModel;

  Command remove;
  remove.group = "models";
  remove.verb = "delete";
  remove.arguments = "MODEL";
  remove.min_positionals = remove.max_positionals = 1;
  remove.summary = "delete a model version and its files (not while a label points at it)";
  remove.run = DeleteModel;

  Command label;
  label.group = "models";
  label.verb = "label";
  label.arguments = "NAME LABEL VERSION";
  label.min_positionals = label.max_positionals = 3;
  label.summary =
      "point LABEL (e.g. stable) of model NAME at VERSION, creating or moving it atomically";
  label.flags = {
      {"expected-version", FlagSpec::Kind::kInt, "N", "none",
       "move the label only if it points at version N now (0: only create it); otherwise "
       "exit with ABORTED and change nothing"},
  };
  label.field_flags = {{"model_name", "NAME"},
                       {"label", "LABEL"},
                       {"version", "VERSION"},
                       {"expected_version", "--expected-version"}};
  label.run = LabelModel;

  Command unlabel;
  unlabel.group = "models";
  unlabel.verb = "unlabel";
  unlabel.arguments = "NAME LABEL";
  unlabel.min_positionals = unlabel.max_positionals = 2;
  unlabel.summary = "remove LABEL of model NAME";
  unlabel.field_flags = {{"model_name", "NAME"}, {"label", "LABEL"}};
  unlabel.run = UnlabelModel;
  return {list, show, remove, label, unlabel};
}

}  // namespace don::client
