// The alignment part of the rig's calibration file (core/calibration_file.h, written by calib/):
// its per-layer, per-channel corrections as a display::ColorAlignment.
#pragma once

#include <string>

#include "core/calibration_file.h"
#include "core/status.h"
#include "display/alignment.h"

namespace fro::display {

// The corrections (scale, offset_px) of every layer; checks them with validate() and that the file
// holds `layer_count` layers. FailedPrecondition when the file has no colour calibration.
Result<ColorAlignment> alignment_from_calibration(const CalibrationFile& file, size_t layer_count, const std::string& what);
// Reads the file (strictly, through core/calibration_file.h) and converts it.
Result<ColorAlignment> read_alignment(const std::string& calibration_path, size_t layer_count);

}  // namespace fro::display
