// froctl's subcommands: one per request of the control protocol (docs/DAEMON.md).
#include <cstdio>
#include <iostream>
#include <sstream>

#include "daemon/froctl/froctl.h"
#include "tools/cli/command.h"
#include "tools/cli/parse.h"
#include "core/json_fields.h"

namespace fro::froctl {
namespace {

// Prints a reply: the JSON with --json, else its human lines.
int print_reply(const cli::Context& ctx, const std::string& name, const Result<nlohmann::json>& reply, const std::string& human = "") {
  if (!reply.ok()) return cli::fail(ctx, name, reply.status());
  return cli::emit(ctx, *reply, human.empty() ? human_lines(*reply) : human);
}

// A job's DONE result, wrapped so --json still prints one object with a class.
int print_job(const cli::Context& ctx, const std::string& name, const std::string& cls, const Result<nlohmann::json>& result) {
  if (!result.ok()) return cli::fail(ctx, name, result.status());
  nlohmann::json out = *result;
  if (!out.is_object()) out = nlohmann::json{{"result", out}};
  out["class"] = cls;
  return cli::emit(ctx, out, human_lines(out));
}

class StatusCommand final : public cli::Command {
 public:
  std::string name() const override { return "status"; }
  std::string summary() const override { return "The daemon's state, job, stream figures and rig"; }
  void declare(cli::Options&) override {}
  int run(const cli::Context& ctx) override {
    Result<nlohmann::json> r = request({{"cmd", "status"}});
    if (!r.ok()) return cli::fail(ctx, name(), r.status());
    const auto& s = *r;
    std::ostringstream h;
    h << "state: " << s["state"].get<std::string>();
    if (!s["detail"].get<std::string>().empty()) h << " (" << s["detail"].get<std::string>() << ")";
    char buf[64];
    std::snprintf(buf, sizeof buf, " for %.1f s\n", s["seconds_in_state"].get<double>());
    h << buf;
    if (!s["job"].is_null()) h << "job: " << s["job"]["id"] << " " << s["job"]["kind"].get<std::string>() << "\n";
    if (!s["stream"].is_null()) {
      const auto& st = s["stream"];
      std::snprintf(buf, sizeof buf, "%.2f fps", st["achieved_fps"].get<double>());
      h << "stream: " << (s["streaming"].get<bool>() ? "running" : "last") << ", " << st["presented"] << " presented, " << st["dropped"]
        << " dropped, " << buf << "\n";
    }
    h << "rig:\n" << human_lines(s["rig"], 2);
    return cli::emit(ctx, s, h.str());
  }
};

class LoadSceneCommand final : public cli::Command {
 public:
  std::string name() const override { return "load-scene"; }
  std::string summary() const override { return "Load a scene file (solver/scene.h), or builtin:fig4"; }
  void declare(cli::Options& o) override { o.positional("path", &path_, "Scene JSON file", true); }
  int run(const cli::Context& ctx) override { return print_reply(ctx, name(), request({{"cmd", "load_scene"}, {"path", path_}})); }

 private:
  std::string path_;
};

class SolveCommand final : public cli::Command {
 public:
  std::string name() const override { return "solve"; }
  std::string summary() const override { return "Solve the loaded scene's layers (fro, ro, lfs, blend)"; }
  void declare(cli::Options& o) override {
    o.option("--method", &method_, "fro | ro | lfs | blend");
    o.option("--weights", &weights_, "uniform | step | acuity (default: the preset's)");
    o.option("--preset", &preset_, "quality | realtime (default: the rig config's)");
    o.option("--model", &model_, "exact | fast (default: the preset's)");
    o.option("--iters", &iters_, "Iterations (0: the preset's)");
    o.option("--out", &out_, "Also write the layer images into this folder");
    o.flag("--evaluate", &evaluate_, "Also measure the layers: metrics per gaze, contrast curves");
    o.option("--evaluate-pupil-samples", &evaluate_samples_, "Pupil samples per side for the measurement (11: the reference, slow)");
  }
  int run(const cli::Context& ctx) override {
    nlohmann::json body = {{"cmd", "solve"}, {"method", method_}};
    if (!weights_.empty()) body["weights"] = weights_;
    if (!preset_.empty()) body["preset"] = preset_;
    if (!model_.empty()) body["model"] = model_;
    if (iters_) body["iters"] = iters_;
    if (!out_.empty()) body["out_dir"] = out_;
    if (evaluate_) {
      body["evaluate"] = true;
      body["evaluate_pupil_samples"] = evaluate_samples_;
    }
    return print_job(ctx, name(), "SOLVE", run_job(ctx, body));
  }

 private:
  std::string method_ = "fro", weights_, preset_, model_, out_;
  int iters_ = 0;
  bool evaluate_ = false;
  int evaluate_samples_ = 3;
};

class ShowCommand final : public cli::Command {
 public:
  std::string name() const override { return "show"; }
  std::string summary() const override { return "Show a solution, a test pattern or black on the panels"; }
  void declare(cli::Options& o) override {
    o.positional("what", &what_, "solution | pattern | black", false);
    o.option("--method", &method_, "Which solved method (default: the last solved)");
    o.option("--pattern", &pattern_, "cross | dots | flat");
  }
  int run(const cli::Context& ctx) override {
    nlohmann::json body = {{"cmd", "show"}, {"what", what_}, {"pattern", pattern_}};
    if (!method_.empty()) body["method"] = method_;
    return print_reply(ctx, name(), request(body));
  }

 private:
  std::string what_ = "solution", method_, pattern_ = "cross";
};

class StreamCommand final : public cli::Command {
 public:
  std::string name() const override { return "stream"; }
  std::string summary() const override { return "Start or stop streaming FRO layers to the panels (start | stop | watch)"; }
  void declare(cli::Options& o) override {
    o.positional("action", &action_, "start | stop | watch", true);
    o.option("--source", &source_, "still | animated | sequence");
    o.option("--sequence-dir", &sequence_dir_, "sequence: folder of scene files");
    o.option("--fps", &fps_, "Frames per second (0: the rig config's)");
    o.option("--duration", &duration_, "Seconds, then stop on its own (0: until 'stream stop')");
  }
  int run(const cli::Context& ctx) override {
    if (action_ == "start") {
      nlohmann::json body = {{"cmd", "stream_start"}, {"source", source_}, {"fps", fps_}, {"duration_s", duration_}};
      if (!sequence_dir_.empty()) body["sequence_dir"] = sequence_dir_;
      return print_reply(ctx, name(), request(body));
    }
    if (action_ == "stop") return print_reply(ctx, name(), request({{"cmd", "stream_stop"}}));
    if (action_ == "watch") return watch(ctx);
    return cli::fail(ctx, name(), InvalidArgument("action must be start, stop or watch, got '" + action_ + "'"));
  }

 private:
  // Follows the frame events until the stream ends; prints the final statistics.
  int watch(const cli::Context& ctx) {
    Result<std::unique_ptr<daemon::Client>> c = connect();
    if (!c.ok()) return cli::fail(ctx, name(), c.status());
    Result<nlohmann::json> sub = (*c)->call({{"cmd", "subscribe"}, {"events", {"frame"}}}, std::chrono::seconds(5));
    if (!sub.ok()) return cli::fail(ctx, name(), sub.status());
    nlohmann::json frames = nlohmann::json::array();
    for (;;) {
      Result<nlohmann::json> m = (*c)->read(std::chrono::seconds(30));
      if (!m.ok()) return cli::fail(ctx, name(), m.status());
      if ((*m)["class"] == "STREAM_END") {
        nlohmann::json out = (*m)["stats"];
        out["class"] = "STREAM_STATS";
        out["why"] = (*m)["why"];
        std::string human = human_lines(out);
        out["frames"] = std::move(frames);  // every FRAME event seen (with --json only: it is long)
        return cli::emit(ctx, out, human);
      }
      if ((*m)["class"] == "FRAME" && frames.size() < 100000) frames.push_back(*m);
      if (!ctx.json && (*m)["class"] == "FRAME") {
        char line[160];
        std::snprintf(line, sizeof line, "frame %6llu  %5.1f fps  latency %6.1f ms  solve %6.1f ms  residual %s\n",
                      static_cast<unsigned long long>((*m)["index"].get<uint64_t>()), (*m)["fps"].get<double>(),
                      (*m)["latency_ms"].get<double>(), (*m)["solve_ms"].get<double>(), (*m)["residual"].dump().c_str());
        std::cout << line << std::flush;
      }
    }
  }
  std::string action_, source_ = "still", sequence_dir_;
  double fps_ = 0, duration_ = 0;
};

class SweepCommand final : public cli::Command {
 public:
  std::string name() const override { return "sweep"; }
  std::string summary() const override { return "Capture the shown methods over stage angles x camera focus"; }
  void declare(cli::Options& o) override {
    o.option("--angles", &angles_, "Stage angles, degrees: FROM:TO:STEP or a list");
    o.option("--focus", &focus_, "Camera focus, diopters: a list (default: the layers' depths)");
    o.option("--methods", &methods_, "Methods to capture, comma separated (default: every solved one)");
    o.option("--out", &out_, "Folder for the photographs");
  }
  int run(const cli::Context& ctx) override {
    Result<std::vector<double>> angles = cli::parse_range_or_list(angles_, "--angles");
    if (!angles.ok()) return cli::fail(ctx, name(), angles.status());
    nlohmann::json body = {{"cmd", "sweep"}, {"angles_deg", *angles}, {"out_dir", out_}};
    if (!focus_.empty()) {
      Result<std::vector<double>> focus = cli::parse_list(focus_, "--focus");
      if (!focus.ok()) return cli::fail(ctx, name(), focus.status());
      body["focus_d"] = *focus;
    }
    if (!methods_.empty()) {
      std::vector<std::string> m;
      std::stringstream ss(methods_);
      for (std::string item; std::getline(ss, item, ',');) m.push_back(item);
      body["methods"] = m;
    }
    if (out_.empty()) return cli::fail(ctx, name(), InvalidArgument("--out is required"));
    return print_job(ctx, name(), "SWEEP", run_job(ctx, body));
  }

 private:
  std::string angles_ = "-5:5:5", focus_, methods_, out_;
};

class StageCommand final : public cli::Command {
 public:
  std::string name() const override { return "stage"; }
  std::string summary() const override { return "The rotation stage: status | home | move DEG | move-by DEG | stop"; }
  void declare(cli::Options& o) override {
    o.positional("action", &action_, "status | home | move | move-by | stop", true);
    o.positional("degrees", &degrees_, "Angle for move / move-by", false);
  }
  int run(const cli::Context& ctx) override {
    std::string action = action_ == "move-by" ? "move_by" : action_;
    nlohmann::json body = {{"cmd", "stage"}, {"action", action}};
    if (action == "move" || action == "move_by") {
      Result<double> deg = cli::parse_number(degrees_, "degrees");
      if (!deg.ok()) return cli::fail(ctx, name(), deg.status());
      body["angle_deg"] = *deg;
    }
    if (action == "status" || action == "stop") return print_reply(ctx, name(), request(body));
    return print_job(ctx, name(), "STAGE", run_job(ctx, body));
  }

 private:
  std::string action_, degrees_;
};

class EventsCommand final : public cli::Command {
 public:
  std::string name() const override { return "events"; }
  std::string summary() const override { return "Subscribe and print events (progress, frame, fault, state, job) as JSON lines"; }
  void declare(cli::Options& o) override {
    o.option("--topics", &topics_, "Comma-separated topics (default: all)");
    o.option("--count", &count_, "Stop after this many events (0: never)");
    o.option("--seconds", &seconds_, "Stop after this long (0: never)");
  }
  int run(const cli::Context& ctx) override {
    Result<std::unique_ptr<daemon::Client>> c = connect();
    if (!c.ok()) return cli::fail(ctx, name(), c.status());
    nlohmann::json body = {{"cmd", "subscribe"}};
    if (!topics_.empty()) {
      std::vector<std::string> t;
      std::stringstream ss(topics_);
      for (std::string item; std::getline(ss, item, ',');) t.push_back(item);
      body["events"] = t;
    }
    Result<nlohmann::json> sub = (*c)->call(body, std::chrono::seconds(5));
    if (!sub.ok()) return cli::fail(ctx, name(), sub.status());
    const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds_ > 0 ? seconds_ : 1e9);
    int n = 0;
    while (std::chrono::steady_clock::now() < end && (count_ == 0 || n < count_)) {
      Result<nlohmann::json> m = (*c)->read(std::chrono::milliseconds(200));
      if (!m.ok()) {
        if (m.status().code() == ErrorCode::kTimeout) continue;
        return cli::fail(ctx, name(), m.status());
      }
      std::cout << m->dump() << "\n" << std::flush;
      ++n;
    }
    return 0;
  }

 private:
  std::string topics_;
  int count_ = 0;
  double seconds_ = 0;
};

class CancelCommand final : public cli::Command {
 public:
  std::string name() const override { return "cancel"; }
  std::string summary() const override { return "Cancel the running job"; }
  void declare(cli::Options& o) override { o.option("--job", &job_, "Job id (0: whatever runs)"); }
  int run(const cli::Context& ctx) override { return print_reply(ctx, name(), request({{"cmd", "cancel"}, {"job", job_}})); }

 private:
  int job_ = 0;
};

class ShutdownCommand final : public cli::Command {
 public:
  std::string name() const override { return "shutdown"; }
  std::string summary() const override { return "Stop frod (cancels the running job; the calibration file is untouched)"; }
  void declare(cli::Options&) override {}
  int run(const cli::Context& ctx) override { return print_reply(ctx, name(), request({{"cmd", "shutdown"}}), "frod is stopping"); }
};

class SimFaultCommand final : public cli::Command {
 public:
  std::string name() const override { return "sim-fault"; }
  std::string summary() const override { return "Simulated rigs: unplug or replug the camera or the stage"; }
  void declare(cli::Options& o) override {
    o.positional("device", &device_, "camera | stage", true);
    o.positional("action", &action_, "unplug | replug", true);
  }
  int run(const cli::Context& ctx) override {
    return print_reply(ctx, name(), request({{"cmd", "sim_fault"}, {"device", device_}, {"action", action_}}));
  }

 private:
  std::string device_, action_;
};

// Any request, as JSON text: for scripts and for trying the protocol by hand.
class RequestCommand final : public cli::Command {
 public:
  std::string name() const override { return "request"; }
  std::string summary() const override { return "Send one request given as JSON ('{\"cmd\":\"sim_truth\"}') and print the reply"; }
  void declare(cli::Options& o) override { o.positional("json", &text_, "The request object", true); }
  int run(const cli::Context& ctx) override {
    Result<nlohmann::json> body = parse_json(text_, "request");
    if (!body.ok()) return cli::fail(ctx, name(), body.status());
    return print_reply(ctx, name(), request(*body));
  }

 private:
  std::string text_;
};

}  // namespace
FRO_REGISTER_COMMAND("froctl", SimFaultCommand);
FRO_REGISTER_COMMAND("froctl", RequestCommand);
FRO_REGISTER_COMMAND("froctl", StatusCommand);
FRO_REGISTER_COMMAND("froctl", LoadSceneCommand);
FRO_REGISTER_COMMAND("froctl", SolveCommand);
FRO_REGISTER_COMMAND("froctl", ShowCommand);
FRO_REGISTER_COMMAND("froctl", StreamCommand);
FRO_REGISTER_COMMAND("froctl", SweepCommand);
FRO_REGISTER_COMMAND("froctl", StageCommand);
FRO_REGISTER_COMMAND("froctl", EventsCommand);
FRO_REGISTER_COMMAND("froctl", CancelCommand);
FRO_REGISTER_COMMAND("froctl", ShutdownCommand);
}  // namespace fro::froctl
