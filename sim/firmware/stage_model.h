// The rotation stage's mechanics, as the simulated firmware drives it: trapezoidal moves under a
// speed and an acceleration limit, backlash between the motor and the output, homing onto a home
// switch, soft limits (refused moves) and hard limits (limit switches that cut the motor), and an
// injectable stall.
//
// Angles: the "true" angle is the output's angle in the stage's own frame (0 at the home switch).
// The reported position is the motor's step count: before homing it counts from wherever the
// stage stood at power-up; homing zeroes it at the switch. Backlash: the output follows the motor
// only once the motor has taken up the gap of backlash_deg, so after a reversal the output lags.
// Motion is analytic in time (piecewise constant acceleration), so any time can be evaluated.
//
// Not thread-safe; SimFirmware locks around it.
#pragma once

#include <cstdint>
#include <optional>
#include <vector>

#include "core/status.h"

namespace fro::sim {

struct StageOptions {
  double max_speed_deg_s = 20.0;
  double accel_deg_s2 = 80.0;
  double homing_speed_deg_s = 10.0;  // the final approach onto the switch
  double homing_backoff_deg = 1.0;   // homing always ends moving in +: it first backs off below the switch
  double backlash_deg = 0.02;
  double soft_min_deg = -60.0, soft_max_deg = 60.0;  // in the homed frame
  double hard_min_deg = -70.0, hard_max_deg = 70.0;  // limit switches, true angles
  // Where the output stands at power-up (true angle). Empty: drawn from the seed in [-20, 20] deg.
  std::optional<double> initial_angle_deg;
  uint64_t seed = 1;
};
Status validate(const StageOptions& options);

class StageModel {
 public:
  enum class EndKind { kReached, kStopped, kHomed, kLimitHit, kStall };
  struct Event {
    EndKind kind = EndKind::kReached;
    double position_deg = 0;  // reported position where it ended
    uint8_t limit_which = 0;  // firmware::kFlagHardLimitMin/Max for kLimitHit
    int64_t at_ns = 0;
  };

  // Options must have passed validate().
  StageModel(const StageOptions& options, int64_t now_ns);

  // Runs the mechanics up to `now_ns`; returns the motion's end if it came by then.
  std::optional<Event> advance(int64_t now_ns);
  // When the current motion ends (or hits a limit, or stalls); empty when at rest.
  std::optional<int64_t> next_event_ns() const;

  // Starts a move to `target_deg` (reported frame). The caller checked homing, limits and busy.
  void start_move(double target_deg, int64_t now_ns);
  void start_home(int64_t now_ns);
  // Decelerates to rest; no-op when at rest. Returns true if something was moving.
  bool stop(int64_t now_ns);
  // The next motion stalls after this fraction of its duration.
  void inject_stall(double fraction) { stall_fraction_ = fraction; }

  bool moving() const { return motion_.has_value(); }
  bool homing() const { return motion_ && motion_->homing; }
  bool homed() const { return homed_; }
  // A stall loses the position.
  void clear_homed() { homed_ = false; }
  double position_deg(int64_t now_ns) const;      // reported (motor count)
  double target_deg() const { return target_deg_; }
  double true_angle_deg(int64_t now_ns) const;    // the output, after backlash
  double true_motor_deg(int64_t now_ns) const;
  bool at_hard_min(int64_t now_ns) const;
  bool at_hard_max(int64_t now_ns) const;
  const StageOptions& options() const { return options_; }
  // Reported = true motor angle - offset.
  double counter_offset_deg() const { return counter_offset_deg_; }

 private:
  struct Phase {
    double duration_s = 0;
    double accel = 0;  // deg/s^2
  };
  struct Motion {
    int64_t t0_ns = 0;
    double p0 = 0, v0 = 0, out0 = 0;  // true motor angle, velocity, output angle at t0
    std::vector<Phase> phases;        // truncated at the end event
    int64_t end_ns = 0;
    EndKind end_kind = EndKind::kReached;
    uint8_t limit_which = 0;
    bool homing = false;
  };
  struct Kinematics {
    double p = 0, v = 0, out = 0;
  };
  Kinematics evaluate(int64_t now_ns) const;
  // Phases of a rest-to-rest move over `distance` (signed) at `speed`.
  std::vector<Phase> trapezoid(double distance, double speed) const;
  // Installs a motion from the state at `now`: truncates it at a limit switch or a stall.
  void begin(int64_t now_ns, std::vector<Phase> phases, EndKind end_kind, bool homing);

  StageOptions options_;
  double motor_ = 0, output_ = 0;  // true angles at rest
  double counter_offset_deg_ = 0;
  double target_deg_ = 0;
  bool homed_ = false;
  std::optional<Motion> motion_;
  std::optional<double> stall_fraction_;
};

}  // namespace fro::sim
