// froctl calibrate axis|color [--interactive]: the rig's calibrations, run by frod. The interactive
// axis calibration reads the arrow keys here, in this terminal, and sends each to frod.
#include <iostream>
#include <optional>
#include <vector>

#include "calib/interactive.h"
#include "daemon/froctl/froctl.h"
#include "tools/cli/command.h"
#include "tools/cli/parse.h"

namespace fro::froctl {
namespace {

// The key as the protocol names it, or empty for keys that only matter locally.
nlohmann::json key_request(calib::Key key) {
  switch (key) {
    case calib::Key::kLeft: return {{"cmd", "axis_key"}, {"key", "left"}};
    case calib::Key::kRight: return {{"cmd", "axis_key"}, {"key", "right"}};
    case calib::Key::kUp: return {{"cmd", "axis_key"}, {"key", "up"}};
    case calib::Key::kDown: return {{"cmd", "axis_key"}, {"key", "down"}};
    case calib::Key::kShiftLeft: return {{"cmd", "axis_key"}, {"key", "left"}, {"coarse", true}};
    case calib::Key::kShiftRight: return {{"cmd", "axis_key"}, {"key", "right"}, {"coarse", true}};
    case calib::Key::kShiftUp: return {{"cmd", "axis_key"}, {"key", "up"}, {"coarse", true}};
    case calib::Key::kShiftDown: return {{"cmd", "axis_key"}, {"key", "down"}, {"coarse", true}};
    case calib::Key::kToggleStep: return {{"cmd", "axis_key"}, {"key", "toggle"}};
    case calib::Key::kEnter: return {{"cmd", "axis_key"}, {"key", "enter"}};
    case calib::Key::kAbort: return {{"cmd", "axis_key"}, {"key", "esc"}};
    default: return nullptr;
  }
}

class CalibrateCommand final : public cli::Command {
 public:
  std::string name() const override { return "calibrate"; }
  std::string summary() const override { return "Calibrate the rotation axis (three-step cross marks) or the colours (dot grids)"; }
  void declare(cli::Options& o) override {
    o.positional("what", &what_, "axis | color", true);
    o.flag("--interactive", &interactive_, "axis: align the crosses yourself with the arrow keys (Enter accepts, Esc aborts)");
    o.option("--angles", &angles_, "axis: stage angles, degrees (FROM:TO:STEP or a list; default: the procedure's)");
    o.option("--frames", &frames_, "color: frames averaged per capture (0: the procedure's)");
  }
  int run(const cli::Context& ctx) override {
    nlohmann::json body;
    if (what_ == "axis") {
      body = {{"cmd", "calibrate_axis"}, {"interactive", interactive_}};
      if (!angles_.empty()) {
        Result<std::vector<double>> a = cli::parse_range_or_list(angles_, "--angles");
        if (!a.ok()) return cli::fail(ctx, name(), a.status());
        body["angles_deg"] = *a;
      }
    } else if (what_ == "color" || what_ == "colour") {
      body = {{"cmd", "calibrate_color"}, {"frames_averaged", frames_}};
    } else {
      return cli::fail(ctx, name(), InvalidArgument("what must be axis or color, got '" + what_ + "'"));
    }
    Result<nlohmann::json> r = interactive_ && what_ == "axis" ? run_interactive(body) : run_job(ctx, body);
    if (!r.ok()) return cli::fail(ctx, name(), r.status());
    nlohmann::json out = *r;
    out["class"] = what_ == "axis" ? "CALIBRATE_AXIS" : "CALIBRATE_COLOR";
    std::string human;
    if (what_ == "axis") {
      char line[256];
      std::snprintf(line, sizeof line, "axis distance %.3f +- %.3f mm (traced), %.3f +- %.3f mm (Eq. 1); residual rms %.4f px\n",
                    out["traced"]["axis_mm"]["value"].get<double>(), out["traced"]["axis_mm"]["std"].get<double>(),
                    out["eq1"]["axis_mm"]["value"].get<double>(), out["eq1"]["axis_mm"]["std"].get<double>(),
                    out["traced"]["residual_rms_px"].get<double>());
      human = line;
    } else {
      char line[256];
      std::snprintf(line, sizeof line, "colour alignment: residual rms %.4f px before, %.4f px after; fringes %.4f px\n",
                    out["residual_rms_before_px"].get<double>(), out["residual_rms_after_px"].get<double>(),
                    out["fringe_rms_measured_px"].get<double>());
      human = line;
    }
    return cli::emit(ctx, out, human);
  }

 private:
  // Starts the job, then forwards keys from this terminal and shows frod's prompts (the status line
  // after each key) and progress lines.
  Result<nlohmann::json> run_interactive(const nlohmann::json& body) {
    FRO_ASSIGN_OR_RETURN(std::unique_ptr<calib::Terminal> terminal, calib::Terminal::open());
    FRO_ASSIGN_OR_RETURN(std::unique_ptr<daemon::Client> client, connect());
    // Events may come before the ACCEPTED reply (the job starts at once): keep them for the loop.
    std::vector<nlohmann::json> early;
    FRO_ASSIGN_OR_RETURN(nlohmann::json accepted,
                         client->call(body, std::chrono::seconds(30), [&early](const nlohmann::json& e) { early.push_back(e); }));
    const uint64_t job = accepted["job"].get<uint64_t>();
    terminal->status("arrows move the front cross (Shift: one coarse step, Tab: fine/coarse), Enter accepts, Esc aborts");
    // Returns the job's result once its DONE came, nothing for any other message.
    auto handle = [&](const nlohmann::json& m) -> std::optional<Result<nlohmann::json>> {
      const std::string cls = m.value("class", "");
      const bool ours = m.value("job", uint64_t{0}) == job;
      if ((cls == "PROMPT" || cls == "PROGRESS") && ours) terminal->status(m.value("message", ""));
      if (cls == "ERROR") terminal->status("frod: " + m.value("message", ""));
      if (cls == "DONE" && ours) {
        terminal->status("");
        if (m["ok"].get<bool>()) return Result<nlohmann::json>(m["result"]);
        return Result<nlohmann::json>(daemon::status_from_error_reply(m["error"]));
      }
      return std::nullopt;
    };
    for (const nlohmann::json& m : early)
      if (auto done = handle(m)) return *done;
    for (;;) {
      Result<calib::Key> key = terminal->read_key(std::chrono::milliseconds(50));
      if (key.ok()) {
        nlohmann::json req = key_request(*key);
        if (!req.is_null()) FRO_RETURN_IF_ERROR(client->send(req));
      }
      for (;;) {
        Result<nlohmann::json> m = client->read(std::chrono::milliseconds(1));
        if (!m.ok()) {
          if (m.status().code() == ErrorCode::kTimeout) break;
          return m.status();
        }
        if (auto done = handle(*m)) return *done;
      }
    }
  }

  std::string what_, angles_;
  bool interactive_ = false;
  int frames_ = 0;
};

}  // namespace
FRO_REGISTER_COMMAND("froctl", CalibrateCommand);
}  // namespace fro::froctl
