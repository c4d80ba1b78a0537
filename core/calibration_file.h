// The rig's calibration file: one JSON document holding the rotation-axis calibration and the
// per-colour alignment (docs/CALIBRATION.md, docs/ALIGNMENT.md). calib/ writes it; display/ and
// solver/ read it. It lives in core/ because display/ may not include calib/.
//
// The reader is strict: a newer schema version, an unknown key, a missing field or a value out of
// range is refused with the field's path, so a file from a newer fro or a hand edit gone wrong is
// never half-understood. The writer is atomic (core/atomic_file.h): a crash mid-write leaves the
// previous file intact.
#pragma once

#include <array>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/status.h"

namespace fro {

// Bump on any change a reader of the previous version would misread; readers refuse newer files.
inline constexpr int kCalibrationSchemaVersion = 1;

struct Estimate {
  double value = 0;
  double std_dev = 0;  // one standard deviation from the fit's covariance; 0 when unknown
};

// One fit of the axis model (the exact traced geometry, or the paper's Eq. 1).
struct AxisFit {
  std::string model;             // "traced" or "eq1"
  Estimate axis_distance_mm;     // r: rotation centre behind the entrance pupil
  Estimate stage_offset_deg;     // true angle = stage reading + offset
  Estimate layer_offset_px;      // front-layer horizontal misregistration seen from the resting pupil
  double residual_rms_px = 0;    // front-layer pixels, over all angles
  double max_abs_residual_px = 0;
  int iterations = 0;
  bool converged = false;
};

struct AxisMeasurement {
  double stage_angle_deg = 0;         // the stage reading
  std::array<double, 2> back_cross_px{0, 0};   // where the back cross was shown (back-layer pixels)
  std::array<double, 2> front_cross_px{0, 0};  // where the front cross overlapped it (front-layer pixels)
  std::array<double, 2> back_seen_camera_px{0, 0};  // the back cross as the camera saw it
  double overlap_error_camera_px = 0;  // the loop's last separation of the two crosses
  int loop_steps = 0;
};

struct AxisCalibration {
  std::string method;    // "cross_marks_auto" or "cross_marks_interactive"
  std::string time_utc;  // ISO 8601, when the measurement ended
  // Inputs.
  int front_layer = 0, back_layer = 1;
  double front_depth_d = 1.0, back_depth_d = 0.4;  // the depths the fit used
  std::string depths_from = "nominal";  // "nominal" (the rig config) or "focus" (measured by a focus sweep)
  int frames_averaged = 1;
  std::vector<AxisMeasurement> measurements;
  // Results: `traced` is the estimate the rig uses; `eq1` is the paper's closed form, for comparison.
  AxisFit traced;
  AxisFit eq1;
};

// Channel index in the arrays below: 0 red, 1 green, 2 blue.
inline constexpr std::array<const char*, 3> kChannelNames{"r", "g", "b"};

// docs/ALIGNMENT.md: the optics image channel c as y = k + m (x - k) + t (relative to the reference
// channel); the correction that cancels it is s = 1 / m, o = -t / m.
struct ChannelAlignment {
  std::array<double, 2> magnification{1, 1};      // m (x, y)
  std::array<double, 2> magnification_std{0, 0};
  std::array<double, 2> shift_px{0, 0};           // t (x, y), panel pixels
  std::array<double, 2> shift_std_px{0, 0};
  std::array<double, 2> scale{1, 1};              // correction s
  std::array<double, 2> offset_px{0, 0};          // correction o
};

struct LayerAlignment {
  std::array<ChannelAlignment, 3> channels;  // r, g, b; the reference channel is the identity
};

struct ColorCalibration {
  std::string method = "dot_grid";
  std::string time_utc;
  int reference_channel = 1;  // green
  // Inputs.
  int dots_x = 0, dots_y = 0;
  int frames_averaged = 1;
  int dots_detected = 0;       // over every layer and channel
  int dots_rejected = 0;       // down-weighted by the robust loss (missing ones are not counted here)
  // Results.
  double residual_rms_before_px = 0;  // channel-to-reference displacement with no correction, panel px
  double residual_rms_after_px = 0;   // fit residual, panel px (inliers)
  std::vector<LayerAlignment> layers;  // one per panel, in rig order
};

struct CalibrationFile {
  int schema_version = kCalibrationSchemaVersion;
  std::string rig_id;
  std::string written_utc;
  std::optional<AxisCalibration> axis;
  std::optional<ColorCalibration> color;
};

nlohmann::json to_json(const CalibrationFile& file);
// `what` names the source in messages ("calib.json").
Result<CalibrationFile> calibration_from_json(const nlohmann::json& json, std::string_view what);
Result<CalibrationFile> parse_calibration(std::string_view text, std::string_view what);

// Reads and checks a calibration file; NotFound when it does not exist.
Result<CalibrationFile> read_calibration_file(const std::string& path);
// Writes atomically, stamping written_utc.
Status write_calibration_file(const std::string& path, CalibrationFile file);

// "2026-12-13T15:40:02Z", now.
std::string utc_now_iso8601();

}  // namespace fro
