#pragma once
// The flags of `don grasp` (tools/grasp_command.cc), declared once: the command's own and one
// per row of core's pipeline option table (core/grasp/pipeline_option_table.h), with their
// defaults for --help, and their translation into core's options. Ranges are core's
// (grasp::ValidateGraspPipelineOptions); an error names the flag, then core's field.

#include <cstdint>
#include <memory>
#include <vector>

#include "absl/status/statusor.h"
#include "core/grasp/grasp_pipeline.h"
#include "core/sim_robot/sim_robot.h"
#include "tools/flags.h"

namespace don::tools {

/// Every flag of `don grasp`, in help order.
std::vector<FlagSpec> GraspFlags();

/// Whether the millimetre-list flags (--contact-depths-mm, --axis-depths-mm) parse; checked
/// first, so that a typo is named before the model loads.
absl::Status CheckMillimetreFlags(const Flags& flags);

/// The table's flags, --contact-depths-mm, --axis-depths-mm and --look-closer-mode over
/// `options`, then core's check of all of `options` (INVALID_ARGUMENT naming the flag).
absl::Status ApplyPipelineFlags(const Flags& flags, grasp::GraspPipelineOptions* options);

/// The simulated robot of the trials: --camera-scale, --finger-pad-mm; noise seeded by `seed`.
absl::StatusOr<std::unique_ptr<robot::SimRobot>> MakeGraspRobot(const Flags& flags, uint32_t seed);

}  // namespace don::tools
