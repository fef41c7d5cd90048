#include "client/output.h"

#include <algorithm>
#include <cmath>
#include <ctime>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "google/protobuf/util/json_util.h"

namespace don::client {

std::string ToJson(const google::protobuf::Message& message) {
  google::protobuf::util::JsonPrintOptions options;
  options.preserve_proto_field_names = true;
  options.always_print_primitive_fields = true;
  std::string json;
  // Serialising a valid message cannot fail; an error here is a bug, not a user error.
  const auto status = google::protobuf::util::MessageToJsonString(message, &json, options);
  if (!status.ok()) return absl::StrCat("{\"error\": \"", status.ToString(), "\"}");
  return json;
}

google::protobuf::Value ToValue(const google::protobuf::Message& message) {
  google::protobuf::Value value;
  const auto status = google::protobuf::util::JsonStringToMessage(ToJson(message), &value);
  if (!status.ok()) value.set_string_value(status.ToString());
  return value;
}

google::protobuf::Value StringValue(const std::string& text) {
  google::protobuf::Value value;
  value.set_string_value(text);
  return value;
}

google::protobuf::Value NumberValue(double number) {
  google::protobuf::Value value;
  value.set_number_value(number);
  return value;
}

google::protobuf::Value BoolValue(bool flag) {
  google::protobuf::Value value;
  value.set_bool_value(flag);
  return value;
}

void Table::Print(std::ostream& out) const {
  std::vector<size_t> widths;
  for (const auto& row : rows_) {
    if (widths.size() < row.size()) widths.resize(row.size(), 0);
    for (size_t i = 0; i < row.size(); ++i) widths[i] = std::max(widths[i], row[i].size());
  }
  for (const auto& row : rows_) {
    std::string line;
    for (size_t i = 0; i < row.size(); ++i) {
      line += row[i];
      if (i + 1 < row.size()) line += std::string(widths[i] - row[i].size() + 2, ' ');
    }
    out << line << "\n";
  }
}

std::string FormatTime(const google::protobuf::Timestamp& time) {
  if (time.seconds() == 0 && time.nanos() == 0) return "-";
  const std::time_t seconds = static_cast<std::time_t>(time.seconds());
  std::tm utc{};
  gmtime_r(&seconds, &utc);
  char text[32];
  std::strftime(text, sizeof(text), "%Y-%m-%d %H:%M:%SZ", &utc);
  return text;
}

std::string FormatDuration(double seconds) {
  if (!std::isfinite(seconds) || seconds < 0) return "?";
  const int64_t s = static_cast<int64_t>(std::llround(seconds));
  if (s < 60) return absl::StrCat(s, "s");
  if (s < 3600) return absl::StrFormat("%dm%02ds", s / 60, s % 60);
  return absl::StrFormat("%dh%02dm", s / 3600, (s % 3600) / 60);
}

std::string JobStateName(v1::JobState state) {
  std::string name = v1::JobState_Name(state);
  const std::string prefix = "JOB_STATE_";
  return name.rfind(prefix, 0) == 0 ? name.substr(prefix.size()) : name;
}

std::string JobTypeName(v1::JobType type) {
  std::string name = v1::JobType_Name(type);
  const std::string prefix = "JOB_TYPE_";
  return name.rfind(prefix, 0) == 0 ? name.substr(prefix.size()) : name;
}

std::string ProgressLine(const v1::Job& job) {
  if (job.has_training() && job.training().has_progress() &&
      job.training().progress().total_steps() > 0) {
    const v1::TrainingProgress& p = job.training().progress();
    std::string line = absl::StrFormat("step %d/%d  loss %.4f  hard-neg %.3f", p.step(),
                                       p.total_steps(), p.loss(), p.hard_negative_rate());
    if (p.steps_per_second() > 0) {
      absl::StrAppend(&line, absl::StrFormat("  %.2f steps/s  ETA %s", p.steps_per_second(),
                                             FormatDuration(p.eta_s())));
    }
    return line;
  }
  std::string line = absl::StrFormat("%s %3.0f%%", JobStateName(job.state()),
                                     100.0 * job.progress().fraction());
  if (!job.progress().message().empty()) absl::StrAppend(&line, "  ", job.progress().message());
  return line;
}

void ProgressPrinter::Update(const v1::Job& job) {
  pending_ = absl::StrCat(job.name(), "  ", ProgressLine(job));
  const auto now = std::chrono::steady_clock::now();
  const auto interval = terminal_ ? std::chrono::milliseconds(100) : std::chrono::seconds(1);
  if (any_ && now - last_ < interval) return;
  if (pending_ == shown_) return;
  if (terminal_) {
    out_ << "\r" << pending_ << "\x1b[K" << std::flush;
  } else {
    out_ << pending_ << "\n" << std::flush;
  }
  shown_ = pending_;
  last_ = now;
  any_ = true;
}

void ProgressPrinter::Finish() {
  if (!pending_.empty() && pending_ != shown_) {
    if (terminal_) {
      out_ << "\r" << pending_ << "\x1b[K";
    } else {
      out_ << pending_ << "\n";
    }
    shown_ = pending_;
    any_ = true;
  }
  if (terminal_ && any_) out_ << "\n";
  out_ << std::flush;
}

}  // namespace don::client
