#include "daemon/requests.h"

#include <algorithm>

#include "core/json_fields.h"

namespace fro::daemon {

namespace {

std::vector<std::string> strings_of(JsonFields& f, const std::string& key) {
  std::vector<std::string> out;
  if (!f.has(key)) {
    (void)f.string_or(key, "");  // marks the key read
    return out;
  }
  const nlohmann::json& a = f.array(key);
  for (size_t i = 0; i < a.size(); ++i) {
    if (!a[i].is_string()) {
      f.fail(key, "[" + std::to_string(i) + "] must be a string, got " + a[i].type_name());
      return {};
    }
    out.push_back(a[i].get<std::string>());
  }
  return out;
}

std::vector<double> numbers_or_empty(JsonFields& f, const std::string& key, NumberRange range) {
  if (!f.has(key)) {
    (void)f.string_or(key, "");
    return {};
  }
  return f.numbers(key, range);
}

}  // namespace

const std::vector<std::string>& event_topics() {
  static const std::vector<std::string> kTopics{"progress", "frame", "fault", "state", "job"};
  return kTopics;
}

const std::vector<std::string>& command_names() {
  static const std::vector<std::string> kNames{"status",          "load_scene", "solve",       "show",       "stream_start",
                                               "stream_stop",     "calibrate_axis", "axis_key", "calibrate_color", "sweep",
                                               "stage",           "subscribe",  "cancel",      "sim_fault",  "sim_truth", "shutdown"};
  return kNames;
}

namespace {
void read_id(JsonFields& f, const Request& r) {
  // parse_request checked the id's type (integer or string); read it so finish() accepts it.
  if (r.body["id"].is_string()) (void)f.string("id");
  else (void)f.number("id");
}
}  // namespace

// Every request's fields: cmd and id belong to the envelope and are always allowed.
#define FRO_REQUEST_FIELDS(r)      \
  JsonFields f((r).body, (r).cmd); \
  (void)f.string("cmd");           \
  if ((r).body.contains("id")) read_id(f, r)

Status parse_no_fields(const Request& r) {
  FRO_REQUEST_FIELDS(r);
  return f.finish();
}

Result<LoadSceneRequest> parse_load_scene(const Request& r) {
  FRO_REQUEST_FIELDS(r);
  LoadSceneRequest q;
  q.path = f.string("path");
  if (f.ok() && q.path.empty()) f.fail("path", "must not be empty");
  FRO_RETURN_IF_ERROR(f.finish());
  return q;
}

Result<SolveRequest> parse_solve(const Request& r) {
  FRO_REQUEST_FIELDS(r);
  SolveRequest q;
  q.method = f.string_or("method", "fro");
  if (f.ok()) f.check_choice("method", q.method, {"fro", "ro", "lfs", "blend"});
  q.weights = f.string_or("weights", "");
  if (f.ok() && !q.weights.empty()) f.check_choice("weights", q.weights, {"uniform", "step", "acuity"});
  q.preset = f.string_or("preset", "");
  if (f.ok() && !q.preset.empty()) f.check_choice("preset", q.preset, {"quality", "realtime"});
  q.model = f.string_or("model", "");
  if (f.ok() && !q.model.empty()) f.check_choice("model", q.model, {"exact", "fast"});
  q.iterations = f.integer_or("iters", 0, {0, 10000});
  q.out_dir = f.string_or("out_dir", "");
  q.evaluate = f.boolean_or("evaluate", false);
  q.evaluate_pupil_samples = f.integer_or("evaluate_pupil_samples", 3, {1, 21});
  FRO_RETURN_IF_ERROR(f.finish());
  return q;
}

Result<ShowRequest> parse_show(const Request& r) {
  FRO_REQUEST_FIELDS(r);
  ShowRequest q;
  q.what = f.string_or("what", "solution");
  if (f.ok()) f.check_choice("what", q.what, {"solution", "pattern", "black"});
  q.method = f.string_or("method", "");
  if (f.ok() && !q.method.empty()) f.check_choice("method", q.method, {"fro", "ro", "lfs", "blend"});
  q.pattern = f.string_or("pattern", "cross");
  if (f.ok()) f.check_choice("pattern", q.pattern, {"cross", "dots", "flat"});
  FRO_RETURN_IF_ERROR(f.finish());
  return q;
}

Result<StreamStartRequest> parse_stream_start(const Request& r) {
  FRO_REQUEST_FIELDS(r);
  StreamStartRequest q;
  q.source = f.string_or("source", "still");
  if (f.ok()) f.check_choice("source", q.source, {"still", "animated", "sequence"});
  q.sequence_dir = f.string_or("sequence_dir", "");
  if (f.ok() && q.source == "sequence" && q.sequence_dir.empty()) f.fail("sequence_dir", "required when source is 'sequence'");
  q.fps = f.number_or("fps", 0, {0, 240});
  q.duration_s = f.number_or("duration_s", 0, {0, 86400});
  FRO_RETURN_IF_ERROR(f.finish());
  return q;
}

Result<CalibrateAxisRequest> parse_calibrate_axis(const Request& r) {
  FRO_REQUEST_FIELDS(r);
  CalibrateAxisRequest q;
  q.interactive = f.boolean_or("interactive", false);
  q.angles_deg = numbers_or_empty(f, "angles_deg", {-90, 90});
  if (f.ok() && q.angles_deg.size() > 64) f.fail("angles_deg", "at most 64 angles");
  FRO_RETURN_IF_ERROR(f.finish());
  return q;
}

Result<AxisKeyRequest> parse_axis_key(const Request& r) {
  FRO_REQUEST_FIELDS(r);
  AxisKeyRequest q;
  q.key = f.string("key");
  if (f.ok()) f.check_choice("key", q.key, {"left", "right", "up", "down", "toggle", "enter", "esc"});
  q.coarse = f.boolean_or("coarse", false);
  FRO_RETURN_IF_ERROR(f.finish());
  return q;
}

Result<CalibrateColorRequest> parse_calibrate_color(const Request& r) {
  FRO_REQUEST_FIELDS(r);
  CalibrateColorRequest q;
  q.frames_averaged = f.integer_or("frames_averaged", 0, {0, 256});
  FRO_RETURN_IF_ERROR(f.finish());
  return q;
}

Result<SweepRequest> parse_sweep(const Request& r) {
  FRO_REQUEST_FIELDS(r);
  SweepRequest q;
  q.angles_deg = f.numbers("angles_deg", {-90, 90});
  q.focus_d = numbers_or_empty(f, "focus_d", {0, 20});
  q.methods = strings_of(f, "methods");
  for (const auto& m : q.methods)
    if (f.ok()) f.check_choice("methods", m, {"fro", "ro", "lfs", "blend"});
  q.out_dir = f.string("out_dir");
  if (f.ok() && q.angles_deg.empty()) f.fail("angles_deg", "must name at least one angle");
  if (f.ok() && q.angles_deg.size() * std::max<size_t>(1, q.focus_d.size()) * std::max<size_t>(1, q.methods.size()) > 4096)
    f.fail("angles_deg", "the sweep would take more than 4096 captures");
  FRO_RETURN_IF_ERROR(f.finish());
  return q;
}

Result<StageRequest> parse_stage(const Request& r) {
  FRO_REQUEST_FIELDS(r);
  StageRequest q;
  q.action = f.string("action");
  if (f.ok()) f.check_choice("action", q.action, {"status", "home", "move", "move_by", "stop"});
  if (q.action == "move" || q.action == "move_by") q.angle_deg = f.number("angle_deg", {-360, 360});
  FRO_RETURN_IF_ERROR(f.finish());
  return q;
}

Result<SubscribeRequest> parse_subscribe(const Request& r) {
  FRO_REQUEST_FIELDS(r);
  SubscribeRequest q;
  q.events = strings_of(f, "events");
  for (const auto& e : q.events) {
    if (!f.ok()) break;
    if (std::find(event_topics().begin(), event_topics().end(), e) == event_topics().end())
      f.fail("events", "unknown topic '" + e + "' (known: progress, frame, fault, state, job)");
  }
  if (f.ok() && q.events.empty()) q.events = event_topics();
  q.enable = f.boolean_or("enable", true);
  FRO_RETURN_IF_ERROR(f.finish());
  return q;
}

Result<CancelRequest> parse_cancel(const Request& r) {
  FRO_REQUEST_FIELDS(r);
  CancelRequest q;
  q.job = static_cast<uint64_t>(f.integer_or("job", 0, {0, 2e9}));
  FRO_RETURN_IF_ERROR(f.finish());
  return q;
}

Result<SimFaultRequest> parse_sim_fault(const Request& r) {
  FRO_REQUEST_FIELDS(r);
  SimFaultRequest q;
  q.device = f.string("device");
  if (f.ok()) f.check_choice("device", q.device, {"camera", "stage"});
  q.action = f.string("action");
  if (f.ok()) f.check_choice("action", q.action, {"unplug", "replug"});
  FRO_RETURN_IF_ERROR(f.finish());
  return q;
}

}  // namespace fro::daemon
