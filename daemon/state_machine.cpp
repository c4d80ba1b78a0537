#include "daemon/state_machine.h"

namespace fro::daemon {

std::string_view state_name(State state) {
  switch (state) {
    case State::kIdle: return "idle";
    case State::kCalibrating: return "calibrating";
    case State::kSolving: return "solving";
    case State::kStreaming: return "streaming";
    case State::kFault: return "fault";
  }
  return "unknown";
}

namespace {
// What the user can do to get out of a state, for refusal messages.
std::string way_out(State s) {
  switch (s) {
    case State::kCalibrating:
    case State::kSolving: return "wait for it to finish or send 'cancel'";
    case State::kStreaming: return "send 'stream_stop' first";
    case State::kFault: return "the daemon recovers when the device returns; 'status' shows the fault";
    case State::kIdle: return "";
  }
  return "";
}
}  // namespace

void StateMachine::set_listener(Listener listener) {
  std::lock_guard lock(mutex_);
  listener_ = std::move(listener);
}

State StateMachine::state() const {
  std::lock_guard lock(mutex_);
  return state_;
}

std::string StateMachine::detail() const {
  std::lock_guard lock(mutex_);
  return detail_;
}

double StateMachine::seconds_in_state() const {
  std::lock_guard lock(mutex_);
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - since_).count();
}

void StateMachine::move(State to, const std::string& why, std::unique_lock<std::mutex>& lock) {
  const State from = state_;
  state_ = to;
  detail_ = why;
  since_ = std::chrono::steady_clock::now();
  Listener listener = listener_;
  lock.unlock();
  if (listener) listener(from, to, why);
}

Status StateMachine::begin(State busy, const std::string& activity, std::string_view command) {
  std::unique_lock lock(mutex_);
  if (state_ != State::kIdle) {
    std::string reason = std::string(command) + ": refused in state '" + std::string(state_name(state_)) + "'";
    if (!detail_.empty()) reason += " (" + detail_ + ")";
    reason += "; " + way_out(state_);
    return FailedPrecondition(reason);
  }
  move(busy, activity, lock);
  return Status::Ok();
}

void StateMachine::end(State busy) {
  std::unique_lock lock(mutex_);
  if (state_ != busy) return;  // a fault came meanwhile; it stays until recovery
  move(State::kIdle, "", lock);
}

void StateMachine::fault(const std::string& reason) {
  std::unique_lock lock(mutex_);
  if (state_ == State::kFault && detail_ == reason) return;
  move(State::kFault, reason, lock);
}

void StateMachine::recovered() {
  std::unique_lock lock(mutex_);
  if (state_ != State::kFault) return;
  move(State::kIdle, "", lock);
}

Status StateMachine::check(std::string_view command, std::initializer_list<State> allowed) const {
  std::lock_guard lock(mutex_);
  for (State s : allowed)
    if (s == state_) return Status::Ok();
  std::string reason = std::string(command) + ": refused in state '" + std::string(state_name(state_)) + "'";
  if (!detail_.empty()) reason += " (" + detail_ + ")";
  const std::string out = way_out(state_);
  if (!out.empty()) reason += "; " + out;
  return FailedPrecondition(reason);
}

}  // namespace fro::daemon
