#pragma once
// The flags of `don grasp` (tools/grasp_command.cc), declared once: the command's own and one
// per row of core's pipeline option table (core/grasp/pipeline_option_table.h), with their
// defaults for --help, and their translation into core's options. Ranges are core's
// (grasp::ValidateGraspPipelineOptions); an error names the flag, then core's field.
//
// The table's options come from core's defaults, then the file of --pipeline-config (a YAML
// map from these flag names to values in their units), then the flags given: a flag on the
// command line wins over the file, even when it equals the default.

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

/// Whether --pipeline-config, the table's flags and the millimetre-list flags
/// (--contact-depths-mm, --axis-depths-mm) parse and are in range; checked first, so that a
/// typo is named before the model loads.
absl::Status CheckPipelineFlags(const Flags& flags);

/// --pipeline-config's file, then the table's flags, --contact-depths-mm, --axis-depths-mm and
/// --look-closer-mode over `options`, then core's check of all of `options` (INVALID_ARGUMENT
/// naming the flag, or the file and its line).
absl::Status ApplyPipelineFlags(const Flags& flags, grasp::GraspPipelineOptions* options);

/// --print-pipeline-config: the table's options (core's defaults, --pipeline-config's file, the
/// flags given) on stdout as a config file that --pipeline-config reads back.
absl::Status PrintPipelineConfig(const Flags& flags);

/// The simulated robot of the trials: --camera-scale, --finger-pad-mm; noise seeded by `seed`.
absl::StatusOr<std::unique_ptr<robot::SimRobot>> MakeGraspRobot(const Flags& flags, uint32_t seed);

}  // namespace don::tools
