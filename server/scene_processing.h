#pragma once
// The ProcessScene job: core's fusion::ProcessScene (TSDF fusion, change detection, rendered
// depth and object masks, overview) on a stored scene, in place, as `don process` does. It needs
// no robot and runs in the server's "processing" lane, so it never waits for the robot or for
// training, nor they for it.
//
// ProcessScene cannot stop between frames, so a cancel or shutdown takes effect before it
// starts; once it runs, the job finishes its scene (seconds to a minute). Processing is
// idempotent (up-to-date steps are skipped), so a job left running by a crash runs again on
// restart.
//
// Thread-safe (one job per scene at a time is the caller's concern: two jobs on one scene
// would write the same files).

#include <string>

#include "absl/status/status.h"
#include "proto/don/v1/scenes.pb.h"
#include "server/job_queue.h"
#include "server/scene_store.h"

namespace don::server {

inline constexpr char kProcessSceneJobType[] = "process_scene";

/// INVALID_ARGUMENT naming the field (scene name, voxel_size_mm); NOT_FOUND for an unknown
/// scene.
absl::Status ValidateProcessSceneRequest(const v1::ProcessSceneRequest& request,
                                         SceneStore& scenes);

class SceneProcessingRunner {
 public:
  /// `scenes` must outlive the runner. `num_threads`: ray-casting threads.
  SceneProcessingRunner(SceneStore* scenes, int num_threads)
      : scenes_(scenes), num_threads_(num_threads) {}

  /// The job handler (params: ProcessSceneRequest as JSON; result: ProcessSceneResult).
  absl::Status Run(JobContext& context);

 private:
  SceneStore* scenes_;
  int num_threads_;
};

}  // namespace don::server
