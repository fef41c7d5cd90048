#include "tools/grasp_report.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/scene/ply_io.h"

namespace don::tools {
namespace {

double Mm(const std::optional<double>& metres) { return metres ? 1e3 * *metres : NAN; }

std::string ExecutionText(const grasp::GraspPointOutcome& outcome) {
  if (!outcome.executed) return "not executed";
  if (!outcome.grasp.contact) return "no contact: " + outcome.grasp.detail;
  if (!outcome.grasp.held) return "not held: " + outcome.grasp.detail;
  return "held " + outcome.grasp.object_name;
}

// The retries (--max-attempts): each executed candidate and what the robot reported.
void PrintAttempts(const grasp::GraspTrialResult& result) {
  const grasp::GraspPointOutcome& outcome = result.outcome;
  if (outcome.attempts.size() <= 1 && outcome.retry_detail.empty()) return;
  std::string line = absl::StrFormat("  attempts: %d;", outcome.attempts.size());
  for (const grasp::GraspAttempt& attempt : outcome.attempts) {
    const grasp::AttemptScore score =
        grasp::ScoreAttempt(result.arrangement.truth, attempt.X_WG, attempt.grasp);
    absl::StrAppendFormat(&line, " %scandidate %d: %s, %.1f mm from target%s;",
                          attempt.scan > 0 ? absl::StrCat("rescan ", attempt.scan, " ") : "",
                          attempt.candidate,
                          attempt.grasp.held      ? "held"
                          : attempt.grasp.contact ? "not held"
                                                  : "no contact",
                          Mm(score.grasp_error_m), score.success ? ", SUCCESS" : "");
  }
  line.pop_back();
  if (!outcome.retry_detail.empty()) absl::StrAppend(&line, "; stopped: ", outcome.retry_detail);
  std::printf("%s\n", line.c_str());
}

// Each view's match and, where a point was triangulated, its errors there.
void PrintViews(const grasp::GraspPointOutcome& outcome) {
  std::string line = "  views:";
  for (size_t i = 0; i < outcome.views.size(); ++i) {
    const grasp::ViewMatch& view = outcome.views[i];
    absl::StrAppendFormat(&line, " %d: d %.3f%s", static_cast<int>(i), view.match.distance,
                          view.accepted ? "" : " (over the threshold)");
    if (view.voted_uv) {
      absl::StrAppendFormat(&line, ", voted %.0f px from its match",
                            (*view.voted_uv - view.match.uv).norm());
    }
    if (view.observation >= 0 && !view.p_W_depth) absl::StrAppend(&line, ", no depth");
    const int k = view.observation;
    if (outcome.point && k >= 0) {
      const auto& inliers = outcome.point->inlier_views;
      const bool in = std::find(inliers.begin(), inliers.end(), k) != inliers.end();
      absl::StrAppendFormat(&line, ", %s %.0f px / %.0f mm", in ? "in" : "out",
                            outcome.point->reprojection_error_px[k],
                            1e3 * outcome.point->depth_error_m[k]);
    }
    absl::StrAppend(&line, i + 1 < outcome.views.size() ? ";" : "");
  }
  std::printf("%s\n", line.c_str());
}

void PrintCloserAndPlan(const grasp::GraspPointOutcome& outcome, const Eigen::Vector3d& p_W_true) {
  if (outcome.closer) {
    const grasp::LookCloserView& closer = *outcome.closer;
    const std::string depth =
        closer.p_W_depth ? absl::StrFormat(
                               ", its depth point %.1f mm from the target and %.1f mm from the "
                               "point before",
                               1e3 * (*closer.p_W_depth - p_W_true).norm(),
                               1e3 * (*closer.p_W_depth - closer.p_W_before).norm())
                         : "";
    std::printf("  closer: d %.3f at (%.0f, %.0f)%s%s; point before %.1f mm from the target%s\n",
                closer.match.distance, closer.match.uv.x(), closer.match.uv.y(), depth.c_str(),
                closer.used ? ", used" : "", 1e3 * (closer.p_W_before - p_W_true).norm(),
                closer.detail.empty() ? "" : (" (" + closer.detail + ")").c_str());
  }
  if (outcome.plan) {
    const grasp::GraspCandidate& best = outcome.plan->best;
    const int feasible = static_cast<int>(outcome.plan->feasible.size());  // 20 at most
    std::printf(
        "  plan: %s, width %.1f mm (opening %.0f mm), antipodal %.0f deg, pads %.0f deg "
        "(%d+ rays), %.1f mm from the located point, approach %.0f deg from vertical, "
        "cost %.2f; %d%s feasible of %d poses (%d seeds, %d wall pinches)\n",
        best.wall_pinch ? "wall pinch" : "pair", 1e3 * best.width_m, 1e3 * best.opening_m,
        best.antipodal_deg, best.pad_normal_deg, best.pad_rays, 1e3 * best.target_distance_m,
        best.approach_from_vertical_deg, best.cost, feasible, feasible >= 20 ? "+" : "",
        outcome.plan->candidates, outcome.plan->seeds, outcome.plan->wall_pinches);
    const grasp::GraspPlan& plan = *outcome.plan;
    std::printf(
        "  plan dropped: %d no partner, %d too wide, %d not antipodal; poses: %d table, %d "
        "cloud, %d unsupported, %d unobserved, %d pad slips; %d bounded; depths tried %d\n",
        plan.no_opposite_contact, plan.too_wide, plan.not_antipodal, plan.table_collisions,
        plan.cloud_collisions, plan.unsupported, plan.unobserved, plan.pad_slips, plan.bounded,
        plan.contact_depths_tried);
    for (const grasp::RejectedPose& r : plan.nearest_rejected) {
      if (r.cost >= plan.best.cost) break;
      std::printf(
          "    dropped, cost %.2f: %s%s, %.1f mm from the point, width %.1f mm, depth %.0f mm, "
          "approach %.0f deg; at (%.1f, %.1f, %.1f) mm in G\n",
          r.cost, r.reason.c_str(), r.wall_pinch ? " (wall pinch)" : "",
          1e3 * r.target_distance_m, 1e3 * r.width_m, 1e3 * r.contact_depth_m,
          r.approach_from_vertical_deg, 1e3 * r.blocking_point_G.x(),
          1e3 * r.blocking_point_G.y(), 1e3 * r.blocking_point_G.z());
    }
  }
}

}  // namespace

void PrintReference(int u, int v, int frame, const model::MultiViewReference& reference) {
  std::string views;
  for (const model::ReferenceProjection& used : reference.used) {
    absl::StrAppendFormat(&views, "%s%d", views.empty() ? "" : ", ", used.view);
    if (used.view != frame) absl::StrAppendFormat(&views, " (d %.3f)", used.distance_to_clicked);
  }
  std::string disagreed;
  for (const model::ReferenceProjection& view : reference.disagreed) {
    absl::StrAppendFormat(&disagreed, "%s%d (d %.3f)", disagreed.empty() ? "" : ", ", view.view,
                          view.distance_to_clicked);
  }
  if (!disagreed.empty()) absl::StrAppend(&views, "; left out, disagreeing: ", disagreed);
  std::printf("reference: pixel (%d, %d) of frame %d, descriptor averaged over %d view(s)%s: %s\n",
              u, v, frame, static_cast<int>(reference.used.size()),
              reference.single_view_reason.empty()
                  ? ""
                  : absl::StrCat(" (", reference.single_view_reason, ")").c_str(),
              views.c_str());
}

void PrintGraspTrial(int trial, const std::string& label, const grasp::GraspTrialResult& result) {
  const grasp::GraspPointOutcome& outcome = result.outcome;
  const grasp::TrialScore& score = result.score;
  const char* name = grasp::GraspPointResultName(outcome.result);
  if (!score.present) {
    std::printf("trial %d (target absent): %s; %s\n", trial, name,
                score.no_match_correct ? "correctly no match" : "WRONG: reported a match");
    return;
  }
  const std::optional<grasp::AttemptScore>& final_attempt = score.final_attempt;
  std::printf(
      "trial %d%s: %s; located point error %.1f mm; grasp %.1f mm from target (nearest "
      "finger %.1f mm); %s; %s%s\n",
      trial, label.c_str(), name, Mm(score.point_error_m),
      final_attempt ? Mm(final_attempt->grasp_error_m) : NAN,
      final_attempt ? Mm(final_attempt->finger_error_m) : NAN, ExecutionText(outcome).c_str(),
      score.success ? (score.tight_success ? "SUCCESS (within 10 mm)" : "SUCCESS") : "failed",
      outcome.detail.empty() ? "" : (" (" + outcome.detail + ")").c_str());
  PrintAttempts(result);
  if (!outcome.points_without_grasp.empty()) {
    std::string line = absl::StrFormat("  points without a grasp before %s:",
                                       outcome.result == grasp::GraspPointResult::kNoGrasp
                                           ? "giving up"
                                           : "the one planned");
    for (const auto& point : outcome.points_without_grasp) {
      absl::StrAppendFormat(&line, " %.1f mm from the target;",
                            1e3 * (point.p_W - result.arrangement.truth.p_W_true).norm());
    }
    line.pop_back();
    std::printf("%s\n", line.c_str());
  }
  PrintViews(outcome);
  PrintCloserAndPlan(outcome, result.arrangement.truth.p_W_true);
  const grasp::GraspPointLatency& latency = outcome.latency;
  std::printf(
      "  latency ms: capture %.0f, inference %.0f, matching %.0f, triangulation %.0f, "
      "planning %.0f (matching + triangulation + planning %.0f)\n",
      1e3 * latency.capture_s, 1e3 * latency.inference_s, 1e3 * latency.matching_s,
      1e3 * latency.triangulation_s, 1e3 * latency.planning_s,
      1e3 * (latency.matching_s + latency.triangulation_s + latency.planning_s));
}

absl::Status WriteGraspTrialCloud(const std::filesystem::path& out, int trial,
                                  const grasp::GraspTrialResult& result) {
  const grasp::GraspPointOutcome& outcome = result.outcome;
  if (!result.score.present || outcome.cloud_W.empty()) return absl::OkStatus();
  scene::PlyData ply;
  ply.vertices = outcome.cloud_W;
  ply.colours.assign(ply.vertices.size(), {160, 160, 160});
  const auto mark = [&ply](const Eigen::Vector3d& p, std::array<unsigned char, 3> colour) {
    // A 2 mm cube of points, so that the mark shows among the cloud's.
    for (int i = 0; i < 27; ++i) {
      const Eigen::Vector3d offset(i % 3 - 1, i / 3 % 3 - 1, i / 9 - 1);
      ply.vertices.push_back((p + 0.001 * offset).cast<float>());
      ply.colours.push_back(colour);
    }
  };
  mark(result.arrangement.truth.p_W_true, {255, 0, 0});
  mark(outcome.p_W, {0, 255, 0});
  if (outcome.plan) {
    mark(outcome.plan->best.contact_a_W, {0, 0, 255});
    mark(outcome.plan->best.contact_b_W, {0, 0, 255});
  }
  return scene::WritePly(ply, out / absl::StrFormat("trial_%02d_cloud.ply", trial));
}

void GraspTrialTotals::Add(const grasp::GraspTrialResult& result) {
  const grasp::TrialScore& score = result.score;
  if (!score.present) {
    ++absent_trials_;
    no_match_correct_ += score.no_match_correct;
    return;
  }
  ++trials_;
  if (score.point_error_m) errors_mm_.push_back(1e3 * *score.point_error_m);
  successes_ += score.success;
  tight_successes_ += score.tight_success;
  first_attempt_successes_ += score.first_attempt_success;
  wrong_object_ += score.wrong_object;
  if (score.final_attempt) {
    executions_ += static_cast<int>(result.outcome.attempts.size());
    retried_trials_ += result.outcome.attempts.size() > 1;
    rescans_ += result.outcome.rescans;
  }
  alternative_trials_ += !result.outcome.points_without_grasp.empty() &&
                         result.outcome.result != grasp::GraspPointResult::kNoGrasp;
}

void GraspTrialTotals::PrintResult() const {
  std::vector<double> errors_mm = errors_mm_;
  std::sort(errors_mm.begin(), errors_mm.end());
  const double median = errors_mm.empty() ? NAN : errors_mm[errors_mm.size() / 2];
  const double trials = std::max(1, trials_);
  std::printf(
      "RESULT trials=%d successes=%d success_rate=%.3f successes_10mm=%d success_rate_10mm=%.3f "
      "first_attempt_successes=%d first_attempt_success_rate=%.3f executions=%d "
      "retried_trials=%d rescans=%d located=%d median_point_error_mm=%.1f "
      "wrong_object_grasps=%d absent_trials=%d no_match_correct=%d no_match_rate=%.3f "
      "alternative_point_trials=%d\n",
      trials_, successes_, successes_ / trials, tight_successes_, tight_successes_ / trials,
      first_attempt_successes_, first_attempt_successes_ / trials, executions_, retried_trials_,
      rescans_, static_cast<int>(errors_mm.size()), median, wrong_object_, absent_trials_,
      no_match_correct_,
      absent_trials_ > 0 ? static_cast<double>(no_match_correct_) / absent_trials_ : NAN,
      alternative_trials_);
}

}  // namespace don::tools
