#include "rig/config.h"

#include <cmath>
#include <filesystem>

#include "core/json_fields.h"

namespace fro::rig {

namespace {

void check_uri(JsonFields& f, const std::string& key, const std::string& uri, bool may_be_empty) {
  if (uri.empty()) {
    if (!may_be_empty) f.fail(key, "must not be empty");
    return;
  }
  if (uri.find(':') == std::string::npos) f.fail(key, "'" + uri + "' is not a URI (scheme:rest, e.g. sim:)");
}

std::pair<int, int> read_size(JsonFields& f, const std::string& key, std::pair<int, int> fallback) {
  if (!f.has(key)) {
    (void)f.string_or(key, "");
    return fallback;
  }
  std::vector<double> v = f.numbers(key, {1, 16384});
  if (!f.ok()) return fallback;
  if (v.size() != 2 || v[0] != std::floor(v[0]) || v[1] != std::floor(v[1])) {
    f.fail(key, "must be [width, height] in whole pixels");
    return fallback;
  }
  return {static_cast<int>(v[0]), static_cast<int>(v[1])};
}

std::pair<double, double> read_pair(JsonFields& f, const std::string& key, std::pair<double, double> fallback, NumberRange range) {
  if (!f.has(key)) {
    (void)f.string_or(key, "");
    return fallback;
  }
  std::vector<double> v = f.numbers(key, range);
  if (!f.ok()) return fallback;
  if (v.size() != 2) {
    f.fail(key, "must be a pair [x, y]");
    return fallback;
  }
  return {v[0], v[1]};
}

Status parse_layer(const nlohmann::json& j, const std::string& path, LayerConfig& l) {
  JsonFields f(j, path);
  l.depth_d = f.number("depth_d", {0, 20});
  l.panel = f.string("panel");
  check_uri(f, "panel", l.panel, false);
  auto res = read_size(f, "res", {l.width_px, l.height_px});
  l.width_px = res.first;
  l.height_px = res.second;
  auto fov = read_pair(f, "fov_deg", {l.fov_x_deg, l.fov_y_deg}, {0, 170, true});
  l.fov_x_deg = fov.first;
  l.fov_y_deg = fov.second;
  l.mirror_x = f.boolean_or("mirror_x", false);
  l.mirror_y = f.boolean_or("mirror_y", false);
  return f.finish();
}

Status parse_camera(const nlohmann::json& j, const std::string& path, CameraConfig& c) {
  JsonFields f(j, path);
  c.uri = f.string_or("uri", c.uri);
  check_uri(f, "uri", c.uri, false);
  c.exposure_us = f.number_or("exposure_us", c.exposure_us, {0, 1e7});
  c.gain_db = f.number_or("gain_db", c.gain_db, {0, 48});
  c.pixel_format = f.string_or("pixel_format", c.pixel_format);
  c.focal_length_mm = f.number_or("focal_length_mm", c.focal_length_mm, {0, 1000, true});
  c.f_number = f.number_or("f_number", c.f_number, {0.5, 64});
  auto sensor = read_pair(f, "sensor_mm", {c.sensor_width_mm, c.sensor_height_mm}, {0, 100, true});
  c.sensor_width_mm = sensor.first;
  c.sensor_height_mm = sensor.second;
  auto res = read_size(f, "res", {c.width_px, c.height_px});
  c.width_px = res.first;
  c.height_px = res.second;
  c.axis_mm = f.number_or("axis_mm", c.axis_mm, {0, 500});
  return f.finish();
}

Status parse_stage(const nlohmann::json& j, const std::string& path, StageConfig& s) {
  JsonFields f(j, path);
  s.uri = f.string_or("uri", s.uri);
  check_uri(f, "uri", s.uri, true);
  s.home_on_open = f.boolean_or("home_on_open", s.home_on_open);
  return f.finish();
}

Status parse_eye(const nlohmann::json& j, const std::string& path, EyeConfig& e) {
  JsonFields f(j, path);
  e.pupil_radius_mm = f.number_or("pupil_radius_mm", e.pupil_radius_mm, {0, 10});
  e.axis_mm = f.number_or("axis_mm", e.axis_mm, {0, 100});
  e.pupil_samples = f.integer_or("pupil_samples", e.pupil_samples, {1, 64});
  auto res = read_size(f, "retina_res", {e.retina_width_px, e.retina_height_px});
  e.retina_width_px = res.first;
  e.retina_height_px = res.second;
  auto fov = read_pair(f, "retina_fov_deg", {e.retina_fov_x_deg, e.retina_fov_y_deg}, {0, 170, true});
  e.retina_fov_x_deg = fov.first;
  e.retina_fov_y_deg = fov.second;
  return f.finish();
}

Status parse_solver(const nlohmann::json& j, const std::string& path, SolverConfig& s) {
  JsonFields f(j, path);
  const std::string preset = f.string_or("preset", s.preset);
  f.check_choice("preset", preset, {"realtime", "quality"});
  if (f.ok()) s = solver_preset(s, preset);
  s.method = f.string_or("method", s.method);
  f.check_choice("method", s.method, {"fro", "ro", "lfs", "blend"});
  s.weights = f.string_or("weights", s.weights);
  f.check_choice("weights", s.weights, {"uniform", "step", "acuity"});
  s.model = f.string_or("model", s.model);
  f.check_choice("model", s.model, {"exact", "fast"});
  s.solver = f.string_or("solver", s.solver);
  f.check_choice("solver", s.solver, {"sart", "fista"});
  s.iterations = f.integer_or("iters", s.iterations, {1, 10000});
  if (f.has("gazes_deg")) s.gazes_deg = f.numbers("gazes_deg", {-89, 89});
  else (void)f.string_or("gazes_deg", "");
  if (f.ok() && s.gazes_deg.empty()) f.fail("gazes_deg", "must name at least one gaze");
  if (f.has("focus_d")) s.focus_d = f.numbers("focus_d", {0, 20});
  else (void)f.string_or("focus_d", "");
  return f.finish();
}

Status parse_network(const nlohmann::json& j, const std::string& path, NetworkConfig& n) {
  JsonFields f(j, path);
  n.host = f.string_or("host", n.host);
  if (f.ok() && n.host.rfind("127.", 0) != 0) f.fail("host", "must be a loopback address (127.x.x.x), got '" + n.host + "'");
  n.port = f.integer_or("port", n.port, {1, 65535});
  n.token = f.string("token");
  if (f.ok() && n.token.size() < 16) f.fail("token", "must be at least 16 characters");
  return f.finish();
}

}  // namespace

SolverConfig solver_preset(const SolverConfig& base, const std::string& preset) {
  SolverConfig s = base;
  s.preset = preset;
  if (preset == "quality") {
    s.model = "exact";
    s.solver = "sart";
    s.iterations = 100;
  } else {
    s.model = "fast";
    s.solver = "sart";
    s.iterations = 5;
  }
  return s;
}

bool RigConfig::uses_sim() const {
  auto is_sim = [](const std::string& uri) { return uri.rfind("sim:", 0) == 0; };
  if (is_sim(camera.uri) || is_sim(stage.uri)) return true;
  for (const auto& l : layers)
    if (is_sim(l.panel)) return true;
  return false;
}

optics::LayerStack RigConfig::layer_stack() const {
  optics::LayerStack stack;
  for (const auto& l : layers) stack.layers.push_back({l.depth_d, {l.width_px, l.height_px, l.fov_x_deg, l.fov_y_deg}});
  return stack;
}

optics::ViewerModel RigConfig::eye_model() const {
  optics::ViewerModel v;
  v.pupil_radius_m = eye.pupil_radius_mm / 1000.0;
  v.axis_distance_m = eye.axis_mm / 1000.0;
  return v;
}

optics::ImageSampling RigConfig::retina() const {
  return {eye.retina_width_px, eye.retina_height_px, eye.retina_fov_x_deg, eye.retina_fov_y_deg};
}

optics::ImageSampling RigConfig::camera_sampling() const {
  const double fx = 2.0 * std::atan(camera.sensor_width_mm / (2.0 * camera.focal_length_mm)) * 180.0 / M_PI;
  const double fy = 2.0 * std::atan(camera.sensor_height_mm / (2.0 * camera.focal_length_mm)) * 180.0 / M_PI;
  return {camera.width_px, camera.height_px, fx, fy};
}

const std::string& default_config_text() {
  static const std::string kText = R"({
  "schema": 1,
  "rig_id": "sim-system2",
  "layers": [
    {"depth_d": 1.0, "panel": "sim:0", "res": [700, 350], "fov_deg": [38, 19]},
    {"depth_d": 0.4, "panel": "sim:1", "res": [700, 350], "fov_deg": [38, 19]}
  ],
  "camera": {"uri": "sim:", "axis_mm": 35},
  "stage": {"uri": "sim:", "home_on_open": true},
  "eye": {"pupil_radius_mm": 4, "axis_mm": 12.5, "pupil_samples": 11, "retina_res": [700, 350], "retina_fov_deg": [38, 19]},
  "solver": {"preset": "realtime", "method": "fro", "weights": "step", "gazes_deg": [-15, -10, -5, 0, 5, 10, 15]},
  "stream": {"fps": 10, "queue_depth": 2},
  "calibration_file": "",
  "sim": "seed=1"
}
)";
  return kText;
}

RigConfig default_config() {
  Result<nlohmann::json> j = parse_json(default_config_text(), "(embedded default)");
  assert(j.ok());
  Result<RigConfig> c = parse_rig_config(*j, "(embedded default)", ".");
  assert(c.ok() && "the embedded default rig config must parse");
  return *c;
}

Result<RigConfig> parse_rig_config(const nlohmann::json& json, const std::string& what, const std::string& base_dir) {
  RigConfig c;
  c.source = what;
  JsonFields f(json, "");
  c.schema = f.integer_or("schema", kRigConfigSchema, {1, 1e6});
  if (f.ok() && c.schema > kRigConfigSchema)
    f.fail("schema", "version " + std::to_string(c.schema) + " is newer than this fro reads (" + std::to_string(kRigConfigSchema) + ")");
  c.rig_id = f.string_or("rig_id", c.rig_id);
  if (f.ok() && c.rig_id.empty()) f.fail("rig_id", "must not be empty");
  const nlohmann::json& layers = f.array("layers");
  if (f.ok() && (layers.empty() || layers.size() > 8)) f.fail("layers", "must hold 1 to 8 layers, got " + std::to_string(layers.size()));
  for (size_t i = 0; f.ok() && i < layers.size(); ++i) {
    LayerConfig l;
    Status s = parse_layer(layers[i], f.child_path("layers", i), l);
    if (!s.ok()) return s.with_context(what);
    c.layers.push_back(l);
  }
  auto sub = [&](const char* key, auto parse, auto& into) -> Status {
    if (!f.has(key)) {
      (void)f.string_or(key, "");
      return Status::Ok();
    }
    const nlohmann::json& o = f.object(key);
    if (!f.ok()) return Status::Ok();  // finish() reports it
    return parse(o, f.child_path(key), into);
  };
  FRO_RETURN_IF_ERROR(sub("camera", parse_camera, c.camera).with_context(what));
  FRO_RETURN_IF_ERROR(sub("stage", parse_stage, c.stage).with_context(what));
  FRO_RETURN_IF_ERROR(sub("eye", parse_eye, c.eye).with_context(what));
  FRO_RETURN_IF_ERROR(sub("solver", parse_solver, c.solver).with_context(what));
  if (f.has("stream")) {
    const nlohmann::json& o = f.object("stream");
    if (f.ok()) {
      JsonFields s(o, "stream");
      c.stream.fps = s.number_or("fps", c.stream.fps, {0, 240, true});
      c.stream.queue_depth = s.integer_or("queue_depth", c.stream.queue_depth, {1, 64});
      auto res = read_size(s, "retina_res", {c.stream.retina_width_px, c.stream.retina_height_px});
      c.stream.retina_width_px = res.first;
      c.stream.retina_height_px = res.second;
      if (s.has("gazes_deg")) c.stream.gazes_deg = s.numbers("gazes_deg", {-89, 89});
      else (void)s.string_or("gazes_deg", "");
      if (s.ok() && c.stream.gazes_deg.empty()) s.fail("gazes_deg", "must name at least one gaze");
      if (s.has("focus_d")) c.stream.focus_d = s.numbers("focus_d", {0, 20});
      else (void)s.string_or("focus_d", "");
      c.stream.pupil_samples = s.integer_or("pupil_samples", c.stream.pupil_samples, {1, 64});
      c.stream.iterations = s.integer_or("iters", c.stream.iterations, {0, 10000});
      c.stream.start = s.string_or("start", c.stream.start);
      s.check_choice("start", c.stream.start, {"auto", "blend", "previous", "patched"});
      c.stream.targets = s.string_or("targets", c.stream.targets);
      s.check_choice("targets", c.stream.targets, {"fast", "exact"});
      FRO_RETURN_IF_ERROR(s.finish().with_context(what));
    }
  } else {
    (void)f.string_or("stream", "");
  }
  if (f.has("network")) {
    const nlohmann::json& o = f.object("network");
    if (f.ok()) {
      NetworkConfig n;
      FRO_RETURN_IF_ERROR(parse_network(o, "network", n).with_context(what));
      c.network = n;
    }
  } else {
    (void)f.string_or("network", "");
  }
  c.calibration_file = f.string_or("calibration_file", "");
  if (f.ok() && !c.calibration_file.empty() && std::filesystem::path(c.calibration_file).is_relative())
    c.calibration_file = (std::filesystem::path(base_dir) / c.calibration_file).lexically_normal().string();
  c.sim = f.string_or("sim", c.sim);
  c.sim_stage_speedup = f.number_or("sim_stage_speedup", c.sim_stage_speedup, {0.1, 1000});
  FRO_RETURN_IF_ERROR(f.finish().with_context(what));
  return c;
}

Result<RigConfig> load_rig_config(const std::string& path) {
  FRO_ASSIGN_OR_RETURN(nlohmann::json j, read_json_file(path, 1u << 20));
  const std::filesystem::path p(path);
  return parse_rig_config(j, path, p.has_parent_path() ? p.parent_path().string() : ".");
}

nlohmann::json to_json(const RigConfig& c) {
  nlohmann::json layers = nlohmann::json::array();
  for (const auto& l : c.layers)
    layers.push_back({{"depth_d", l.depth_d}, {"panel", l.panel}, {"res", {l.width_px, l.height_px}},
                      {"fov_deg", {l.fov_x_deg, l.fov_y_deg}}, {"mirror_x", l.mirror_x}, {"mirror_y", l.mirror_y}});
  nlohmann::json j = {
      {"schema", c.schema},
      {"rig_id", c.rig_id},
      {"layers", layers},
      {"camera",
       {{"uri", c.camera.uri}, {"exposure_us", c.camera.exposure_us}, {"gain_db", c.camera.gain_db}, {"pixel_format", c.camera.pixel_format},
        {"focal_length_mm", c.camera.focal_length_mm}, {"f_number", c.camera.f_number},
        {"sensor_mm", {c.camera.sensor_width_mm, c.camera.sensor_height_mm}}, {"res", {c.camera.width_px, c.camera.height_px}},
        {"axis_mm", c.camera.axis_mm}}},
      {"stage", {{"uri", c.stage.uri}, {"home_on_open", c.stage.home_on_open}}},
      {"eye",
       {{"pupil_radius_mm", c.eye.pupil_radius_mm}, {"axis_mm", c.eye.axis_mm}, {"pupil_samples", c.eye.pupil_samples},
        {"retina_res", {c.eye.retina_width_px, c.eye.retina_height_px}}, {"retina_fov_deg", {c.eye.retina_fov_x_deg, c.eye.retina_fov_y_deg}}}},
      {"solver",
       {{"preset", c.solver.preset}, {"method", c.solver.method}, {"weights", c.solver.weights}, {"model", c.solver.model},
        {"solver", c.solver.solver}, {"iters", c.solver.iterations}, {"gazes_deg", c.solver.gazes_deg}, {"focus_d", c.solver.focus_d}}},
      {"stream",
       {{"fps", c.stream.fps}, {"queue_depth", c.stream.queue_depth}, {"retina_res", {c.stream.retina_width_px, c.stream.retina_height_px}},
        {"gazes_deg", c.stream.gazes_deg}, {"focus_d", c.stream.focus_d}, {"pupil_samples", c.stream.pupil_samples},
        {"iters", c.stream.iterations}, {"start", c.stream.start}, {"targets", c.stream.targets}}},
      {"calibration_file", c.calibration_file},
      {"sim", c.sim},
      {"sim_stage_speedup", c.sim_stage_speedup},
  };
  if (c.network) j["network"] = {{"host", c.network->host}, {"port", c.network->port}, {"token", c.network->token}};
  return j;
}

}  // namespace fro::rig
