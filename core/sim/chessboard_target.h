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

#include "core/geometry/rigid_transform.h"
#include "core/sim/mesh.h"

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

}  // namespace don::sim
