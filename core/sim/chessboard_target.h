#pragma once
// A chessboard calibration target for the simulated world: a flat box whose top face carries a
// black-and-white chessboard with a white margin, resting on the table.
//
// Frames (metres):
//   O  the object frame (mesh.h): origin at the centre of the bottom face, z up. The checkered
//      area is centred on the top face (z = thickness); the board's rows run along x_O.
//   B  the board frame of calib/chessboard.h (OpenCV's object points): origin at the first inner
//      corner, x_B = x_O, y_B = -y_O, z_B = -z_O (into the board). Inner corner (a, b) is at
//      p_BQ = (a s, b s, 0). The square between corners (0, 0) and (1, 1) is black, so that
//      calib::DetectChessboard() returns the corners in this order in every view.
// The texture is sRGB; black squares are grey level 20, white ones 235.

#include <memory>
#include <vector>

#include "absl/status/statusor.h"
#include "core/geometry/rigid_transform.h"
#include "core/sim/mesh.h"
#include "core/sim/world.h"

namespace don::sim {

struct ChessboardTargetOptions {
  int inner_cols = 9;           ///< inner corners per row (along x_B), >= 2
  int inner_rows = 6;           ///< inner corners per column (along y_B), >= 2
  double square_size_m = 0.03;  ///< > 0
  double margin_squares = 1.0;  ///< white border around the squares, in squares
  double thickness_m = 0.005;
  int texture_px_per_square = 64;
};

/// The target's model, named "chessboard_target" (category "other"). Checks its options.
std::shared_ptr<ObjectModel> MakeChessboardTarget(const ChessboardTargetOptions& options = {});

/// X_OB: the board frame B (see the file comment) in the target's object frame O.
geometry::RigidTransform ChessboardTargetX_OB(const ChessboardTargetOptions& options = {});

/// The target put alone on the table for a calibration: the world's objects are set aside
/// while it lies there, and put back (same poses, deformations and instance ids) by Remove() or,
/// failing that, the destructor. Not thread-safe: mutates the world (which must outlive it).
class ScopedChessboardTarget {
 public:
  /// Sets the current objects aside, adds the target at X_WO (origin on the table) and commits.
  static absl::StatusOr<std::unique_ptr<ScopedChessboardTarget>> Place(
      SimWorld* world, const geometry::RigidTransform& X_WO,
      const ChessboardTargetOptions& options = {});
  ~ScopedChessboardTarget();
  ScopedChessboardTarget(const ScopedChessboardTarget&) = delete;
  ScopedChessboardTarget& operator=(const ScopedChessboardTarget&) = delete;

  /// Where the board frame B lies: X_WO * X_OB.
  const geometry::RigidTransform& X_WB() const { return X_WB_; }
  /// Takes the target away and puts the objects back (and commits). Idempotent.
  absl::Status Remove();

 private:
  ScopedChessboardTarget(SimWorld* world, std::vector<PlacedObject> set_aside)
      : world_(world), set_aside_(std::move(set_aside)) {}

  SimWorld* world_;
  std::vector<PlacedObject> set_aside_;
  geometry::RigidTransform X_WB_ = geometry::RigidTransform::Identity();
  bool removed_ = false;
};

}  // namespace don::sim
