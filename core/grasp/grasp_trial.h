#pragma once
// Scoring a grasp trial against the truth (paper Sec. 5.4): did GraspPoint locate and grasp
// the point the user clicked? Used by every trial runner (`don grasp`, GraspingService's
// simulated trials) so that their figures mean the same; the truth comes from the simulator
// (core/sim_robot/sim_trial.h) or, on a real robot, from a person.
//
// A trial's target is present (its object is on the table, the clicked point at p_W_true) or
// absent (the right answer is NO_MATCH). Scores:
//   located point error  |p_W - p_W_true| wherever a point was located (grasped or not);
//   grasp error          p_W_true's distance to the segment between the two finger contacts
//                        (robot::DistanceToGraspedSegment; not their midpoint: a pinch of a
//                        4 cm part grasps the point on its top with both fingers 2 cm away);
//   success              executed, held, on the target object (not a look-alike), and the grasp
//                        error within kTrialSuccessRadiusM (20 mm; the tighter 10 mm is
//                        reported beside it).
// Frames: W robot base, G gripper (y_G the closing axis). Metres. Plain functions; thread-safe.

#include <optional>
#include <string>

#include "Eigen/Core"
#include "core/geometry/rigid_transform.h"
#include "core/grasp/grasp_pipeline.h"
#include "core/robot/robot.h"

namespace don::grasp {

inline constexpr double kTrialSuccessRadiusM = 0.020;
inline constexpr double kTrialTightSuccessRadiusM = 0.010;

/// What a trial aims at.
struct TrialTruth {
  bool present = true;      ///< false: the target is not on the table
  std::string object_name;  ///< the target's object (robot::GraspOutcome::object_name)
  Eigen::Vector3d p_W_true = Eigen::Vector3d::Zero();  ///< the clicked point, now
};

/// One executed grasp.
struct AttemptScore {
  std::optional<double> grasp_error_m;   ///< with contact: to the finger-contact segment
  std::optional<double> finger_error_m;  ///< with contact: to the nearer finger contact
  bool held = false;
  bool right_object = false;   ///< held the target's object
  bool success = false;        ///< held, right object, grasp_error_m <= kTrialSuccessRadiusM
  bool tight_success = false;  ///< the same within kTrialTightSuccessRadiusM
};

AttemptScore ScoreAttempt(const TrialTruth& truth, const geometry::RigidTransform& X_WG,
                          const robot::GraspOutcome& grasp);

struct TrialScore {
  bool present = true;
  /// A point was located (MATCH_FOUND or NO_GRASP), and its error.
  bool located = false;
  std::optional<double> point_error_m;
  /// The final executed grasp (the last attempt) and the first; absent when nothing ran.
  std::optional<AttemptScore> final_attempt;
  std::optional<AttemptScore> first_attempt;
  bool success = false;        ///< final_attempt->success
  bool tight_success = false;  ///< final_attempt->tight_success
  bool first_attempt_success = false;
  bool wrong_object = false;  ///< the final grasp held another object
  /// Target absent: the pipeline answered NO_MATCH.
  bool no_match_correct = false;
};

TrialScore ScoreTrial(const TrialTruth& truth, const GraspPointOutcome& outcome);

}  // namespace don::grasp
