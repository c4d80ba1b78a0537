// The daemon's states (docs/DAEMON.md): idle, calibrating, solving, streaming, fault. Busy states are
// entered from idle only, so two pieces of work never share the rig; a command that does not fit the
// state is refused with the reason. Thread safe: the I/O thread asks, the job and health threads move.
#pragma once

#include <chrono>
#include <functional>
#include <mutex>
#include <string>
#include <string_view>

#include "core/status.h"

namespace fro::daemon {

enum class State { kIdle, kCalibrating, kSolving, kStreaming, kFault };
std::string_view state_name(State state);

class StateMachine {
 public:
  // Called after every change, outside the lock: from, to, and why (the activity or fault reason).
  using Listener = std::function<void(State from, State to, const std::string& why)>;
  void set_listener(Listener listener);

  State state() const;
  // The activity of a busy state ("calibrate_axis", "capture_sweep") or the fault's reason.
  std::string detail() const;
  double seconds_in_state() const;

  // Enters `busy` from idle for `activity`. Refused (FailedPrecondition naming the state and what to
  // do) from any other state. `command` names the request in the message.
  Status begin(State busy, const std::string& activity, std::string_view command);
  // Leaves a busy state for idle. A fault entered meanwhile stays.
  void end(State busy);
  // Enters the fault state from any state (the work that was running must stop on its own).
  void fault(const std::string& reason);
  // Leaves the fault state for idle.
  void recovered();

  // Ok when `command` may run in the current state given the states it accepts; else the reason.
  Status check(std::string_view command, std::initializer_list<State> allowed) const;

 private:
  void move(State to, const std::string& why, std::unique_lock<std::mutex>& lock);
  mutable std::mutex mutex_;
  State state_ = State::kIdle;
  std::string detail_;
  std::chrono::steady_clock::time_point since_ = std::chrono::steady_clock::now();
  Listener listener_;
};

}  // namespace fro::daemon
