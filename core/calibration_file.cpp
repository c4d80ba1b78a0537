#include "core/calibration_file.h"

#include <cmath>
#include <ctime>

#include "core/atomic_file.h"
#include "core/json_fields.h"

namespace fro {

namespace {

using nlohmann::json;

constexpr NumberRange kPositive{0.0, std::numeric_limits<double>::infinity(), true};
constexpr NumberRange kNonNegative{0.0};

json estimate_json(const Estimate& e) { return {{"value", e.value}, {"std_dev", e.std_dev}}; }
json pair_json(const std::array<double, 2>& p) { return json::array({p[0], p[1]}); }

json fit_json(const AxisFit& f) {
  return {{"model", f.model},
          {"axis_distance_mm", estimate_json(f.axis_distance_mm)},
          {"stage_offset_deg", estimate_json(f.stage_offset_deg)},
          {"layer_offset_px", estimate_json(f.layer_offset_px)},
          {"residual_rms_px", f.residual_rms_px},
          {"max_abs_residual_px", f.max_abs_residual_px},
          {"iterations", f.iterations},
          {"converged", f.converged}};
}

json axis_json(const AxisCalibration& a) {
  json ms = json::array();
  for (const AxisMeasurement& m : a.measurements) {
    ms.push_back({{"stage_angle_deg", m.stage_angle_deg},
                  {"back_cross_px", pair_json(m.back_cross_px)},
                  {"front_cross_px", pair_json(m.front_cross_px)},
                  {"back_seen_camera_px", pair_json(m.back_seen_camera_px)},
                  {"overlap_error_camera_px", m.overlap_error_camera_px},
                  {"loop_steps", m.loop_steps}});
  }
  return {{"method", a.method},
          {"time_utc", a.time_utc},
          {"inputs",
           {{"front_layer", a.front_layer},
            {"back_layer", a.back_layer},
            {"front_depth_d", a.front_depth_d},
            {"back_depth_d", a.back_depth_d},
            {"depths_from", a.depths_from},
            {"frames_averaged", a.frames_averaged},
            {"measurements", ms}}},
          {"results", {{"traced", fit_json(a.traced)}, {"eq1", fit_json(a.eq1)}}}};
}

json color_json(const ColorCalibration& c) {
  json layers = json::array();
  for (const LayerAlignment& l : c.layers) {
    json channels = json::object();
    for (size_t ch = 0; ch < 3; ++ch) {
      const ChannelAlignment& a = l.channels[ch];
      channels[kChannelNames[ch]] = {{"magnification", pair_json(a.magnification)},
                                     {"magnification_std", pair_json(a.magnification_std)},
                                     {"shift_px", pair_json(a.shift_px)},
                                     {"shift_std_px", pair_json(a.shift_std_px)},
                                     {"scale", pair_json(a.scale)},
                                     {"offset_px", pair_json(a.offset_px)}};
    }
    layers.push_back(channels);
  }
  return {{"method", c.method},
          {"time_utc", c.time_utc},
          {"inputs",
           {{"reference_channel", kChannelNames[static_cast<size_t>(c.reference_channel)]},
            {"dots_x", c.dots_x},
            {"dots_y", c.dots_y},
            {"frames_averaged", c.frames_averaged}}},
          {"results",
           {{"dots_detected", c.dots_detected},
            {"dots_rejected", c.dots_rejected},
            {"residual_rms_before_px", c.residual_rms_before_px},
            {"residual_rms_after_px", c.residual_rms_after_px},
            {"layers", layers}}}};
}

// Reading. Each reader takes the object and its path and reports through the JsonFields it builds.

Status read_estimate(const json& j, const std::string& path, Estimate* out) {
  JsonFields f(j, path);
  out->value = f.number("value");
  out->std_dev = f.number("std_dev", kNonNegative);
  return f.finish();
}

Status read_pair(JsonFields& f, const std::string& key, std::array<double, 2>* out, NumberRange range = {}) {
  std::vector<double> v = f.numbers(key, range);
  if (f.ok() && v.size() != 2) f.fail(key, "must hold 2 numbers (x, y), got " + std::to_string(v.size()));
  if (f.ok()) *out = {v[0], v[1]};
  return Status::Ok();
}

Status read_fit(const json& j, const std::string& path, AxisFit* out) {
  JsonFields f(j, path);
  out->model = f.string("model");
  if (f.ok() && out->model != "traced" && out->model != "eq1")
    f.fail("model", "must be \"traced\" or \"eq1\", got \"" + out->model + "\"");
  const json& r = f.object("axis_distance_mm");
  const json& s = f.object("stage_offset_deg");
  const json& l = f.object("layer_offset_px");
  out->residual_rms_px = f.number("residual_rms_px", kNonNegative);
  out->max_abs_residual_px = f.number("max_abs_residual_px", kNonNegative);
  out->iterations = f.integer("iterations", kNonNegative);
  out->converged = f.boolean("converged");
  FRO_RETURN_IF_ERROR(f.finish());
  FRO_RETURN_IF_ERROR(read_estimate(r, f.child_path("axis_distance_mm"), &out->axis_distance_mm));
  FRO_RETURN_IF_ERROR(read_estimate(s, f.child_path("stage_offset_deg"), &out->stage_offset_deg));
  FRO_RETURN_IF_ERROR(read_estimate(l, f.child_path("layer_offset_px"), &out->layer_offset_px));
  if (out->axis_distance_mm.value < 0)
    return ParseError(f.child_path("axis_distance_mm") + ".value: must be >= 0, got " +
                      std::to_string(out->axis_distance_mm.value));
  return Status::Ok();
}

Status read_axis(const json& j, const std::string& path, AxisCalibration* out) {
  JsonFields f(j, path);
  out->method = f.string("method");
  if (f.ok() && out->method != "cross_marks_auto" && out->method != "cross_marks_interactive")
    f.fail("method", "must be \"cross_marks_auto\" or \"cross_marks_interactive\", got \"" + out->method + "\"");
  out->time_utc = f.string("time_utc");
  const json& inputs = f.object("inputs");
  const json& results = f.object("results");
  FRO_RETURN_IF_ERROR(f.finish());

  JsonFields in(inputs, f.child_path("inputs"));
  out->front_layer = in.integer("front_layer", kNonNegative);
  out->back_layer = in.integer("back_layer", kNonNegative);
  out->front_depth_d = in.number("front_depth_d", kNonNegative);
  out->back_depth_d = in.number("back_depth_d", kNonNegative);
  out->depths_from = in.string("depths_from");
  if (in.ok() && out->depths_from != "nominal" && out->depths_from != "focus")
    in.fail("depths_from", "must be \"nominal\" or \"focus\", got \"" + out->depths_from + "\"");
  out->frames_averaged = in.integer("frames_averaged", {1.0});
  const json& ms = in.array("measurements");
  FRO_RETURN_IF_ERROR(in.finish());
  out->measurements.clear();
  for (size_t i = 0; i < ms.size(); ++i) {
    JsonFields m(ms[i], in.child_path("measurements", i));
    AxisMeasurement a;
    a.stage_angle_deg = m.number("stage_angle_deg", {-90.0, 90.0});
    read_pair(m, "back_cross_px", &a.back_cross_px).ok();
    read_pair(m, "front_cross_px", &a.front_cross_px).ok();
    read_pair(m, "back_seen_camera_px", &a.back_seen_camera_px).ok();
    a.overlap_error_camera_px = m.number("overlap_error_camera_px", kNonNegative);
    a.loop_steps = m.integer("loop_steps", kNonNegative);
    FRO_RETURN_IF_ERROR(m.finish());
    out->measurements.push_back(a);
  }

  JsonFields res(results, f.child_path("results"));
  const json& traced = res.object("traced");
  const json& eq1 = res.object("eq1");
  FRO_RETURN_IF_ERROR(res.finish());
  FRO_RETURN_IF_ERROR(read_fit(traced, res.child_path("traced"), &out->traced));
  return read_fit(eq1, res.child_path("eq1"), &out->eq1);
}

Status read_channel(const json& j, const std::string& path, ChannelAlignment* out) {
  JsonFields f(j, path);
  read_pair(f, "magnification", &out->magnification, kPositive).ok();
  read_pair(f, "magnification_std", &out->magnification_std, kNonNegative).ok();
  read_pair(f, "shift_px", &out->shift_px).ok();
  read_pair(f, "shift_std_px", &out->shift_std_px, kNonNegative).ok();
  read_pair(f, "scale", &out->scale, kPositive).ok();
  read_pair(f, "offset_px", &out->offset_px).ok();
  return f.finish();
}

Status read_color(const json& j, const std::string& path, ColorCalibration* out) {
  JsonFields f(j, path);
  out->method = f.string("method");
  if (f.ok() && out->method != "dot_grid") f.fail("method", "must be \"dot_grid\", got \"" + out->method + "\"");
  out->time_utc = f.string("time_utc");
  const json& inputs = f.object("inputs");
  const json& results = f.object("results");
  FRO_RETURN_IF_ERROR(f.finish());

  JsonFields in(inputs, f.child_path("inputs"));
  std::string ref = in.string("reference_channel");
  out->reference_channel = -1;
  for (size_t c = 0; c < 3; ++c)
    if (ref == kChannelNames[c]) out->reference_channel = static_cast<int>(c);
  if (in.ok() && out->reference_channel < 0)
    in.fail("reference_channel", "must be \"r\", \"g\" or \"b\", got \"" + ref + "\"");
  out->dots_x = in.integer("dots_x", {2.0});
  out->dots_y = in.integer("dots_y", {2.0});
  out->frames_averaged = in.integer("frames_averaged", {1.0});
  FRO_RETURN_IF_ERROR(in.finish());

  JsonFields res(results, f.child_path("results"));
  out->dots_detected = res.integer("dots_detected", kNonNegative);
  out->dots_rejected = res.integer("dots_rejected", kNonNegative);
  out->residual_rms_before_px = res.number("residual_rms_before_px", kNonNegative);
  out->residual_rms_after_px = res.number("residual_rms_after_px", kNonNegative);
  const json& layers = res.array("layers");
  FRO_RETURN_IF_ERROR(res.finish());
  if (layers.empty()) return ParseError(res.child_path("layers") + ": must hold one entry per layer, got none");
  out->layers.clear();
  for (size_t i = 0; i < layers.size(); ++i) {
    const std::string lpath = res.child_path("layers", i);
    JsonFields lf(layers[i], lpath);
    std::array<const json*, 3> ch{};
    for (size_t c = 0; c < 3; ++c) ch[c] = &lf.object(kChannelNames[c]);
    FRO_RETURN_IF_ERROR(lf.finish());
    LayerAlignment la;
    for (size_t c = 0; c < 3; ++c)
      FRO_RETURN_IF_ERROR(read_channel(*ch[c], lpath + "." + kChannelNames[c], &la.channels[c]));
    out->layers.push_back(la);
  }
  return Status::Ok();
}

}  // namespace

nlohmann::json to_json(const CalibrationFile& file) {
  json j = {{"schema_version", file.schema_version}, {"rig_id", file.rig_id}, {"written_utc", file.written_utc}};
  if (file.axis) j["axis"] = axis_json(*file.axis);
  if (file.color) {
    j["color"] = color_json(*file.color);
    // The correction alone in display/'s own form (display::color_alignment_from_json), so the
    // display can apply it without knowing the rest of the schema. color.results is the source.
    json layers = json::array();
    for (const LayerAlignment& l : file.color->layers) {
      json lj = json::object();
      for (size_t c = 0; c < 3; ++c)
        lj[kChannelNames[c]] = {{"scale", pair_json(l.channels[c].scale)}, {"offset", pair_json(l.channels[c].offset_px)}};
      layers.push_back(lj);
    }
    j["alignment"] = {{"layers", layers}};
  }
  return j;
}

Result<CalibrationFile> calibration_from_json(const nlohmann::json& j, std::string_view what) {
  const std::string where(what);
  // The version first, alone: a newer file is refused for its version, not for a key we do not know.
  if (j.is_object() && j.contains("schema_version")) {
    const json& v = j["schema_version"];
    if (v.is_number_integer() && v.get<long long>() > kCalibrationSchemaVersion)
      return Unsupported(where + ": schema_version " + std::to_string(v.get<long long>()) +
                         " is newer than this fro reads (" + std::to_string(kCalibrationSchemaVersion) +
                         "): update fro or recalibrate");
  }
  JsonFields f(j, "");
  CalibrationFile out;
  out.schema_version = f.integer("schema_version", {1.0});
  out.rig_id = f.string("rig_id");
  out.written_utc = f.string("written_utc");
  const bool has_axis = f.has("axis"), has_color = f.has("color");
  const json& axis = has_axis ? f.object("axis") : j;
  const json& color = has_color ? f.object("color") : j;
  // Derived from color.results (see to_json); only its shape is checked here.
  if (f.has("alignment")) {
    const json& al = f.object("alignment");
    size_t color_layers = 0;
    if (has_color && color.is_object()) {
      auto r = color.find("results");
      if (r != color.end() && r->is_object()) {
        auto l = r->find("layers");
        if (l != r->end() && l->is_array()) color_layers = l->size();
      }
    }
    auto al_layers = al.is_object() ? al.find("layers") : al.end();
    if (f.ok() && (!has_color || al_layers == al.end() || !al_layers->is_array() || al_layers->size() != color_layers))
      f.fail("alignment", "must hold one entry per layer of color.results.layers (it is derived from them)");
  }
  FRO_RETURN_IF_ERROR(f.finish().with_context(where));
  if (has_axis) {
    AxisCalibration a;
    FRO_RETURN_IF_ERROR(read_axis(axis, "axis", &a).with_context(where));
    out.axis = std::move(a);
  }
  if (has_color) {
    ColorCalibration c;
    FRO_RETURN_IF_ERROR(read_color(color, "color", &c).with_context(where));
    out.color = std::move(c);
  }
  return out;
}

Result<CalibrationFile> parse_calibration(std::string_view text, std::string_view what) {
  FRO_ASSIGN_OR_RETURN(json j, parse_json(text, what));
  return calibration_from_json(j, what);
}

Result<CalibrationFile> read_calibration_file(const std::string& path) {
  FRO_ASSIGN_OR_RETURN(std::string text, read_file(path, 16u << 20));
  return parse_calibration(text, path);
}

Status write_calibration_file(const std::string& path, CalibrationFile file) {
  file.schema_version = kCalibrationSchemaVersion;
  file.written_utc = utc_now_iso8601();
  return write_file_atomic(path, to_json(file).dump(2) + "\n");
}

std::string utc_now_iso8601() {
  std::time_t now = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&now, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

}  // namespace fro
