#pragma once
// Output helpers for donctl: proto messages as JSON (for --json), aligned tables, timestamps,
// durations and the live progress line of a watched job.

#include <chrono>
#include <ostream>
#include <string>
#include <vector>

#include "google/protobuf/message.h"
#include "google/protobuf/struct.pb.h"
#include "google/protobuf/timestamp.pb.h"
#include "proto/don/v1/jobs.pb.h"

namespace don::client {

/// One line of JSON (proto3 JSON mapping with the .proto field names, e.g. "frame_count", and
/// every field, defaults included, so scripts need not know the defaults).
std::string ToJson(const google::protobuf::Message& message);

/// A message as a JSON value, for building composite outputs from google.protobuf.Struct.
google::protobuf::Value ToValue(const google::protobuf::Message& message);
google::protobuf::Value StringValue(const std::string& text);
google::protobuf::Value NumberValue(double number);
google::protobuf::Value BoolValue(bool value);

/// Columns padded to their widest cell, two spaces apart; the first row is the header.
class Table {
 public:
  explicit Table(std::vector<std::string> header) { rows_.push_back(std::move(header)); }
  void Add(std::vector<std::string> row) { rows_.push_back(std::move(row)); }
  void Print(std::ostream& out) const;
  size_t size() const { return rows_.size() - 1; }

 private:
  std::vector<std::vector<std::string>> rows_;
};

/// "2026-12-13 21:25:38Z", or "-" when unset.
std::string FormatTime(const google::protobuf::Timestamp& time);
/// "45s", "3m05s", "1h02m".
std::string FormatDuration(double seconds);
/// "QUEUED", "RUNNING", ... (the enum name without its JOB_STATE_ prefix).
std::string JobStateName(v1::JobState state);
/// "COLLECT_SCENES" / "TRAIN_MODEL".
std::string JobTypeName(v1::JobType type);

/// One line describing where a job is: for a training job "step 12/50  loss 0.1234  hard-neg
/// 0.312  3.2 steps/s  ETA 12s"; otherwise "42%  <the server's progress message>".
std::string ProgressLine(const v1::Job& job);

/// Prints the progress lines of a watched job to a stream: on a terminal one line redrawn in
/// place (at most 10 times a second), otherwise one line per second at most, always the last.
class ProgressPrinter {
 public:
  ProgressPrinter(std::ostream& out, bool terminal) : out_(out), terminal_(terminal) {}
  void Update(const v1::Job& job);
  /// Prints the last line if throttling held it back and ends the line.
  void Finish();

 private:
  std::ostream& out_;
  bool terminal_;
  std::string pending_, shown_;
  std::chrono::steady_clock::time_point last_{};
  bool any_ = false;
};

}  // namespace don::client
