// The rig config (docs/DAEMON.md, "The rig config"): the layers and their panels, the camera, the
// stage, the eye model, the solver preset, the streaming rate and the calibration file, with every
// backend named by a URI. frod, froctl's helpers and fro's commands read it; with no file, the
// embedded default is the simulated rig.
//
// The parser is strict (core/json_fields.h): unknown keys, wrong types and values out of range are
// refused with the field's path ("rig.json: layers[1].depth_d: must be >= 0, got -1").
#pragma once

#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/status.h"
#include "optics/layer_stack.h"
#include "optics/sampling.h"
#include "optics/viewer.h"

namespace fro::rig {

inline constexpr int kRigConfigSchema = 1;

struct LayerConfig {
  double depth_d = 1.0;          // where the optics float the panel, diopters
  std::string panel;             // panel URI: "sim:0", "x11::99@0,0,700x350", "file:DIR"
  int width_px = 700, height_px = 350;
  double fov_x_deg = 38.0, fov_y_deg = 19.0;
  bool mirror_x = false, mirror_y = false;  // the beam splitter mirrors a panel
};

struct CameraConfig {
  std::string uri = "sim:";      // "aravis:127.0.0.1", "v4l2:/dev/video0", "sim:"
  double exposure_us = 0;        // 0: the calibrations expose automatically
  double gain_db = 0;
  std::string pixel_format;      // SFNC name; empty: the backend's default
  // The nominal optics (what the calibrations start from): a 12 mm lens at f/2.8 on a 6.4 x 3.6 mm
  // 1280 x 720 sensor, turning about an axis 35 mm behind its entrance pupil.
  double focal_length_mm = 12.0, f_number = 2.8;
  double sensor_width_mm = 6.4, sensor_height_mm = 3.6;
  int width_px = 1280, height_px = 720;
  double axis_mm = 35.0;
};

struct StageConfig {
  std::string uri = "sim:";      // "usb:1209:0001", "usb:1209:0001:SERIAL", "sim:"; empty: no stage
  bool home_on_open = true;
};

struct EyeConfig {
  double pupil_radius_mm = 4.0;
  double axis_mm = 12.5;          // rotation centre behind the pupil
  int pupil_samples = 11;         // per side
  int retina_width_px = 700, retina_height_px = 350;
  double retina_fov_x_deg = 38.0, retina_fov_y_deg = 19.0;
};

struct SolverConfig {
  std::string preset = "realtime";  // realtime | quality: the defaults of the fields below
  std::string method = "fro";
  std::string weights = "step";
  std::string model = "fast";       // exact | fast
  std::string solver = "sart";      // sart | fista
  int iterations = 5;
  std::vector<double> gazes_deg = {-15, -10, -5, 0, 5, 10, 15};
  std::vector<double> focus_d;      // empty: automatic
};

// Streaming solves a real-time problem: by default a coarser retina, three gazes and three focal
// depths, with the realtime preset's iterations (0: the preset's).
struct StreamConfig {
  double fps = 10.0;
  int queue_depth = 2;
  int retina_width_px = 350, retina_height_px = 175;
  std::vector<double> gazes_deg = {-10, 0, 10};
  std::vector<double> focus_d = {0.4, 0.7, 1.0};
  int pupil_samples = 5;
  int iterations = 0;
  // Where each frame's solve starts: "previous" (the last solved frame's layers: a still scene goes
  // on converging frame after frame, but a moving object ghosts where it was), "blend" (the frame's
  // own linear blend: no ghost; the blend costs about 12 % of the rate at the realtime size,
  // docs/PERFORMANCE.md), "auto": previous while the scene is unchanged, blend when it changed, or
  // "patched" (the default): previous while unchanged; when changed, previous with the frame's own
  // blend where the blend changed, and only what the changed rows see updated. Why the default: a
  // moving object on a still background solved 1.5x faster than auto with a lower residual, a still
  // scene gets auto's layers bit for bit (docs/DAEMON.md, "The streaming pipeline").
  std::string start = "patched";
  // The target retinal images: "fast" (each scene plane blurred and warped by the fast model, as
  // the solver's realtime preset does) or "exact" (traced; several times the cost of the
  // iterations at the stream's size).
  std::string targets = "fast";
};

struct NetworkConfig {
  std::string host = "127.0.0.1";  // loopback only
  int port = 7777;
  std::string token;               // required
};

struct RigConfig {
  int schema = kRigConfigSchema;
  std::string rig_id = "sim-system2";
  std::vector<LayerConfig> layers;
  CameraConfig camera;
  StageConfig stage;
  EyeConfig eye;
  SolverConfig solver;
  StreamConfig stream;
  std::string calibration_file;     // resolved against the config's folder; empty: none kept
  std::optional<NetworkConfig> network;
  // Options of the simulated rig behind every "sim:" URI (sim/rig.h parse_sim_spec): "seed=3,noise=off".
  std::string sim = "seed=1";
  // The simulated stage's clock runs this many times faster than real time (1: real time).
  double sim_stage_speedup = 1.0;
  std::string source;               // the file it came from ("(embedded default)")

  bool uses_sim() const;
  optics::LayerStack layer_stack() const;
  optics::ViewerModel eye_model() const;
  optics::ImageSampling retina() const;
  optics::ImageSampling camera_sampling() const;
};

// The paper's system 2 on the simulated rig, as JSON text (what frod --print-config shows).
const std::string& default_config_text();
RigConfig default_config();

// `base_dir` resolves a relative calibration_file; `what` names the source in messages.
Result<RigConfig> parse_rig_config(const nlohmann::json& json, const std::string& what, const std::string& base_dir);
Result<RigConfig> load_rig_config(const std::string& path);
nlohmann::json to_json(const RigConfig& config);

// The same preset the config names, with the request's overrides (empty / 0: the preset's).
SolverConfig solver_preset(const SolverConfig& base, const std::string& preset);

}  // namespace fro::rig
