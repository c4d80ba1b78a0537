// The typed form of each control request (docs/DAEMON.md). Each parser is strict: unknown keys,
// wrong types and values out of range are refused with the field's path ("solve.iters: must be in
// [1, 10000], got 0"), so a misspelt field never silently falls back to a default.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/status.h"
#include "daemon/protocol.h"

namespace fro::daemon {

struct LoadSceneRequest {
  std::string path;  // a scene JSON file (solver/scene.h), or "builtin:fig4"
};

struct SolveRequest {
  std::string method = "fro";   // fro | ro | lfs | blend
  std::string weights;          // uniform | step | acuity; empty: the preset's
  std::string preset;           // quality | realtime; empty: the rig config's
  std::string model;            // exact | fast; empty: the preset's
  int iterations = 0;           // 0: the preset's
  std::string out_dir;          // optional: also write the layer images here
  bool evaluate = false;        // also measure the layers (metrics per gaze, contrast curves)
  int evaluate_pupil_samples = 3;  // per side, for the metrics and contrast renders
};

struct ShowRequest {
  std::string what = "solution";  // solution | pattern | black
  std::string method;             // which solved method to show (empty: the last solved)
  std::string pattern = "cross";  // pattern: cross | dots | flat
};

struct StreamStartRequest {
  std::string source = "still";  // still | animated | sequence
  std::string sequence_dir;      // sequence: a folder of scene JSON files, played in name order
  double fps = 0;                // 0: the rig config's
  double duration_s = 0;         // 0: until stream_stop
};

struct CalibrateAxisRequest {
  bool interactive = false;
  std::vector<double> angles_deg;  // empty: the procedure's default angles
};

// A key from the interactive axis calibration's terminal (froctl): moves the front cross, accepts
// the overlap for the current angle, or aborts.
struct AxisKeyRequest {
  std::string key;  // left | right | up | down | toggle (fine/coarse step) | enter | esc
  bool coarse = false;
};

struct CalibrateColorRequest {
  int frames_averaged = 0;  // 0: the procedure's default
};

struct SweepRequest {
  std::vector<double> angles_deg;
  std::vector<double> focus_d;
  std::vector<std::string> methods;  // empty: every method solved so far
  std::string out_dir;               // where the photographs go (required)
};

struct StageRequest {
  std::string action;  // status | home | move | move_by | stop
  double angle_deg = 0;
};

struct SubscribeRequest {
  std::vector<std::string> events;  // progress | frame | fault | state | job
  bool enable = true;
};

// Simulated rigs only: pull or plug back a device's cable (tests, demonstrations of the fault state).
struct SimFaultRequest {
  std::string device;  // camera | stage
  std::string action;  // unplug | replug
};

struct CancelRequest {
  uint64_t job = 0;  // 0: whatever runs
};

// The event topics a client may subscribe to.
const std::vector<std::string>& event_topics();

Result<LoadSceneRequest> parse_load_scene(const Request& r);
Result<SolveRequest> parse_solve(const Request& r);
Result<ShowRequest> parse_show(const Request& r);
Result<StreamStartRequest> parse_stream_start(const Request& r);
Result<CalibrateAxisRequest> parse_calibrate_axis(const Request& r);
Result<AxisKeyRequest> parse_axis_key(const Request& r);
Result<CalibrateColorRequest> parse_calibrate_color(const Request& r);
Result<SweepRequest> parse_sweep(const Request& r);
Result<StageRequest> parse_stage(const Request& r);
Result<SubscribeRequest> parse_subscribe(const Request& r);
Result<CancelRequest> parse_cancel(const Request& r);
Result<SimFaultRequest> parse_sim_fault(const Request& r);
// Requests with no fields but cmd and id (status, stream_stop, ...): refuses any other key.
Status parse_no_fields(const Request& r);

// Every command the daemon knows, for "unknown command" messages and froctl's help.
const std::vector<std::string>& command_names();

}  // namespace fro::daemon
