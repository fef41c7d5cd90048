#include "core/grasp/grasp_trial.h"

#include <algorithm>

namespace don::grasp {

AttemptScore ScoreAttempt(const TrialTruth& truth, const geometry::RigidTransform& X_WG,
                          const robot::GraspOutcome& grasp) {
  AttemptScore score;
  score.held = grasp.held;
  if (!grasp.contact) return score;
  const Eigen::Vector3d y_G = X_WG.linear().col(1);
  const Eigen::Vector3d& mid = grasp.contact_midpoint_W;
  const double half = grasp.width_m / 2;
  score.finger_error_m = std::min((mid + half * y_G - truth.p_W_true).norm(),
                                  (mid - half * y_G - truth.p_W_true).norm());
  score.grasp_error_m = robot::DistanceToGraspedSegment(grasp, y_G, truth.p_W_true);
  score.right_object = grasp.held && grasp.object_name == truth.object_name;
  score.success = score.right_object && *score.grasp_error_m <= kTrialSuccessRadiusM;
  score.tight_success = score.right_object && *score.grasp_error_m <= kTrialTightSuccessRadiusM;
  return score;
}

TrialScore ScoreTrial(const TrialTruth& truth, const GraspPointOutcome& outcome) {
  TrialScore score;
  score.present = truth.present;
  if (!truth.present) {
    score.no_match_correct = outcome.result == GraspPointResult::kNoMatch;
    return score;
  }
  score.located = outcome.result == GraspPointResult::kMatchFound ||
                  outcome.result == GraspPointResult::kNoGrasp;
  if (score.located) score.point_error_m = (outcome.p_W - truth.p_W_true).norm();
  if (outcome.result != GraspPointResult::kMatchFound || !outcome.executed ||
      outcome.attempts.empty()) {
    return score;
  }
  score.final_attempt = ScoreAttempt(truth, outcome.X_WG, outcome.grasp);
  score.first_attempt =
      ScoreAttempt(truth, outcome.attempts.front().X_WG, outcome.attempts.front().grasp);
  score.success = score.final_attempt->success;
  score.tight_success = score.final_attempt->tight_success;
  score.first_attempt_success = score.first_attempt->success;
  score.wrong_object = outcome.grasp.held && !score.final_attempt->right_object;
  return score;
}

}  // namespace don::grasp
