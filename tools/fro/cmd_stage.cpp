// fro stage: drive the rig microcontroller's rotation stage (docs/protocol.md) until the daemon
// exists. `--device usb:1209:0001` talks to the hardware through libusb; `--device sim:` to the
// simulated firmware, on simulated time (a fresh, unhomed stage each run: use --home).
#include <cstdio>
#include <memory>
#include <sstream>

#include "firmware-host/rig_device.h"
#include "sim/firmware/sim_firmware.h"
#include "tools/cli/command.h"
#include "tools/cli/parse.h"

namespace fro {
namespace {

nlohmann::json status_json(const firmware::StageStatus& s) {
  return {
      {"position_deg", s.position_deg},
      {"target_deg", s.target_deg},
      {"moving", s.moving},
      {"homed", s.homed},
      {"homing", s.homing},
      {"hard_limit_min", s.hard_limit_min},
      {"hard_limit_max", s.hard_limit_max},
      {"soft_limit_min", s.soft_limit_min},
      {"soft_limit_max", s.soft_limit_max},
      {"faults", firmware::fault_names(s.faults)},
      {"move_id", s.move_id},
  };
}

nlohmann::json identity_json(const firmware::DeviceIdentity& id) {
  return {
      {"protocol_version", id.protocol_version},
      {"firmware_version", id.firmware_version},
      {"serial", id.serial},
      {"capabilities", id.capabilities},
      {"soft_limits_deg", {id.soft_min_deg, id.soft_max_deg}},
      {"max_speed_deg_s", id.max_speed_deg_s},
      {"accel_deg_s2", id.accel_deg_s2},
      {"layer_count", id.layer_count},
  };
}

nlohmann::json move_json(const firmware::MoveReport& m) {
  return {
      {"move_id", m.move_id},
      {"start_deg", m.start_deg},
      {"target_deg", m.target_deg},
      {"end_deg", m.end_deg},
      {"outcome", firmware::move_outcome_name(m.outcome)},
      {"duration_s", m.duration_s},
      {"status_polls", m.status_polls},
  };
}

class StageCommand final : public cli::Command {
 public:
  std::string name() const override { return "stage"; }
  std::string summary() const override { return "Home, move or query the rotation stage through the rig microcontroller"; }
  void declare(cli::Options& o) override {
    o.positional("action", &action_, "home | move | move-by | stop | status", true);
    o.positional("degrees", &degrees_, "Target angle for move, or the step for move-by, in degrees (0.001 deg resolution)", false);
    o.option("--device", &device_, "usb:VID:PID[:SERIAL] (default usb:1209:0001 is the rig) or sim:");
    o.flag("--home", &home_first_, "Home first when the stage is not homed (a sim: stage starts unhomed every run)");
    o.option("--seed", &seed_, "sim: seed of the simulated firmware (its power-up angle)");
    o.option("--timeout-ms", &timeout_ms_, "Reply timeout per attempt, ms");
  }

  int run(const cli::Context& ctx) override {
    Result<nlohmann::json> out = execute();
    if (!out.ok()) return cli::fail(ctx, name(), out.status());
    const nlohmann::json& j = *out;
    std::ostringstream human;
    human << j["device"].get<std::string>() << " (firmware " << j["identity"]["firmware_version"].get<std::string>() << ", serial "
          << j["identity"]["serial"].get<std::string>() << ")\n";
    if (j.contains("home")) human << "homed in " << j["home"]["duration_s"].get<double>() << " s\n";
    if (j.contains("move"))
      human << "moved " << j["move"]["start_deg"].get<double>() << " -> " << j["move"]["end_deg"].get<double>() << " deg ("
            << j["move"]["outcome"].get<std::string>() << ") in " << j["move"]["duration_s"].get<double>() << " s\n";
    const auto& s = j["status"];
    human << "position " << s["position_deg"].get<double>() << " deg, " << (s["moving"].get<bool>() ? "moving" : "at rest") << ", "
          << (s["homed"].get<bool>() ? "homed" : "not homed") << ", faults " << s["faults"].get<std::string>();
    return cli::emit(ctx, j, human.str());
  }

 private:
  Result<nlohmann::json> execute() {
    if (action_ != "home" && action_ != "move" && action_ != "move-by" && action_ != "stop" && action_ != "status")
      return InvalidArgument("action '" + action_ + "': expected home, move, move-by, stop or status");
    const bool needs_degrees = action_ == "move" || action_ == "move-by";
    if (needs_degrees && degrees_.empty()) return InvalidArgument(action_ + ": give the angle in degrees, e.g. `fro stage " + action_ + " 5`");
    if (!needs_degrees && !degrees_.empty()) return InvalidArgument(action_ + " takes no angle, got '" + degrees_ + "'");
    double degrees = 0;
    if (needs_degrees) {
      FRO_ASSIGN_OR_RETURN(degrees, cli::parse_number(degrees_, "degrees"));
    }
    if (timeout_ms_ < 1 || timeout_ms_ > 60000) return InvalidArgument("--timeout-ms must be in [1, 60000], got " + std::to_string(timeout_ms_));
    if (seed_ < 0) return InvalidArgument("--seed must be >= 0, got " + std::to_string(seed_));

    firmware::DeviceRegistry registry;
    firmware::add_hardware_backends(registry);
    std::shared_ptr<sim::SimFirmware> simulated;
    if (device_.rfind("sim:", 0) == 0) {
      sim::SimFirmwareOptions so;
      so.seed = static_cast<uint64_t>(seed_);
      FRO_ASSIGN_OR_RETURN(simulated, sim::SimFirmware::create(so));
      sim::add_firmware_backend(registry, simulated);
    }
    firmware::RigDeviceOptions options;
    options.reply_timeout = std::chrono::milliseconds(timeout_ms_);
    FRO_ASSIGN_OR_RETURN(std::unique_ptr<firmware::RigDevice> dev, registry.open(device_, options));

    nlohmann::json j = {{"class", "STAGE"}, {"device", dev->description()}, {"action", action_}, {"identity", identity_json(dev->identity())}};
    if (action_ == "home" || (home_first_ && !dev->last_status().homed && action_ != "status" && action_ != "stop")) {
      FRO_ASSIGN_OR_RETURN(firmware::MoveReport home, dev->home());
      j["home"] = move_json(home);
    }
    if (action_ == "move") {
      FRO_ASSIGN_OR_RETURN(firmware::MoveReport move, dev->move_to(degrees));
      j["move"] = move_json(move);
    } else if (action_ == "move-by") {
      FRO_ASSIGN_OR_RETURN(firmware::MoveReport move, dev->move_by(degrees));
      j["move"] = move_json(move);
    } else if (action_ == "stop") {
      FRO_ASSIGN_OR_RETURN(firmware::StageStatus st, dev->stop());
      (void)st;
    }
    FRO_ASSIGN_OR_RETURN(firmware::StageStatus st, dev->status());
    j["status"] = status_json(st);
    const auto& stats = dev->stats();
    j["link"] = {{"requests", stats.requests}, {"retries", stats.retries}, {"timeouts", stats.timeouts},
                 {"crc_errors", stats.frames.crc_errors}, {"reconnects", stats.reconnects}};
    if (simulated) {
      // The simulation's truth, shown beside what the device reported (never used above).
      j["clock"] = "simulated";
      j["sim_truth"] = {{"true_mechanical_angle_deg", simulated->true_mechanical_angle_deg()},
                        {"backlash_deg", simulated->options().stage.backlash_deg}};
    } else {
      j["clock"] = "real";
    }
    return j;
  }

  std::string action_, degrees_, device_ = "usb:1209:0001";
  bool home_first_ = false;
  int seed_ = 1;
  int timeout_ms_ = 250;
};

}  // namespace
FRO_REGISTER_COMMAND("fro", StageCommand);
}  // namespace fro
