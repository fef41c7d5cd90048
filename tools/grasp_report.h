#pragma once
// What `don grasp` prints and writes about its trials (tools/grasp_command.cc): one block per
// trial (its outcome and scores, each view's match, the plan, the closer look, the retries,
// the stage latencies), the fused cloud with the truth marked (--out), and the RESULT line
// over all trials. Scores come from core (grasp::ScoreTrial); this only formats them.

#include <filesystem>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "core/sim_robot/sim_trial.h"
#include "core/model/reference_views.h"

namespace don::tools {

/// Prints the reference: the views averaged, each with its descriptor's distance from the
/// clicked view's, or why the clicked view alone was used.
void PrintReference(int u, int v, int frame, const model::MultiViewReference& reference);

/// Prints trial `trial`'s block; `label` follows "trial N" (e.g. " (bootie)").
void PrintGraspTrial(int trial, const std::string& label, const grasp::GraspTrialResult& result);

/// trial_NN_cloud.ply in `out`: the fused cloud (grey), the true target (red), the located
/// point (green), the planned contacts (blue). Nothing when no cloud was fused.
absl::Status WriteGraspTrialCloud(const std::filesystem::path& out, int trial,
                                  const grasp::GraspTrialResult& result);

/// The counts over trials and the RESULT line.
class GraspTrialTotals {
 public:
  void Add(const grasp::GraspTrialResult& result);
  void PrintResult() const;

 private:
  int trials_ = 0, successes_ = 0, tight_successes_ = 0, first_attempt_successes_ = 0;
  int executions_ = 0, retried_trials_ = 0, rescans_ = 0, wrong_object_ = 0;
  int alternative_trials_ = 0;  ///< located at an alternative point, and planned there
  int absent_trials_ = 0, no_match_correct_ = 0;
  std::vector<double> errors_mm_;
};

}  // namespace don::tools
