#include "sim/firmware/stage_model.h"

#include <algorithm>
#include <cmath>
#include <random>

#include "firmware-host/protocol.h"

namespace fro::sim {
namespace {

constexpr double kLimitEpsilonDeg = 1e-9;

std::string num(double v) { return std::to_string(v); }

// The first t in [0, T] where p + v t + a t^2 / 2 = x, if any.
std::optional<double> first_crossing(double p, double v, double a, double T, double x) {
  const double c = p - x;
  if (std::abs(c) < 1e-12) return 0.0;
  std::vector<double> roots;
  if (std::abs(a) < 1e-12) {
    if (std::abs(v) > 1e-12) roots.push_back(-c / v);
  } else {
    const double disc = v * v - 2 * a * c;
    if (disc >= 0) {
      const double s = std::sqrt(disc);
      roots.push_back((-v - s) / a);
      roots.push_back((-v + s) / a);
    }
  }
  std::optional<double> best;
  for (double t : roots)
    if (t >= 0 && t <= T && (!best || t < *best)) best = t;
  return best;
}

}  // namespace

Status validate(const StageOptions& o) {
  auto positive = [](double v, const char* name) -> Status {
    if (!std::isfinite(v) || v <= 0) return InvalidArgument(std::string("stage.") + name + " must be > 0, got " + num(v));
    return Status::Ok();
  };
  FRO_RETURN_IF_ERROR(positive(o.max_speed_deg_s, "max_speed_deg_s"));
  FRO_RETURN_IF_ERROR(positive(o.accel_deg_s2, "accel_deg_s2"));
  FRO_RETURN_IF_ERROR(positive(o.homing_speed_deg_s, "homing_speed_deg_s"));
  FRO_RETURN_IF_ERROR(positive(o.homing_backoff_deg, "homing_backoff_deg"));
  if (!std::isfinite(o.backlash_deg) || o.backlash_deg < 0 || o.backlash_deg > 5)
    return InvalidArgument("stage.backlash_deg must be in [0, 5], got " + num(o.backlash_deg));
  if (!(o.soft_min_deg < o.soft_max_deg)) return InvalidArgument("stage.soft_min_deg must be < soft_max_deg");
  if (!(o.hard_min_deg < 0 && o.hard_max_deg > 0))
    return InvalidArgument("stage: the home switch at 0 must lie between the limit switches, got [" + num(o.hard_min_deg) + ", " +
                           num(o.hard_max_deg) + "]");
  if (o.hard_min_deg > -o.homing_backoff_deg)
    return InvalidArgument("stage.hard_min_deg = " + num(o.hard_min_deg) + " leaves no room for the homing backoff of " +
                           num(o.homing_backoff_deg) + " deg");
  if (o.initial_angle_deg && !(*o.initial_angle_deg > o.hard_min_deg && *o.initial_angle_deg < o.hard_max_deg))
    return InvalidArgument("stage.initial_angle_deg = " + num(*o.initial_angle_deg) + " lies outside the limit switches");
  return Status::Ok();
}

StageModel::StageModel(const StageOptions& options, int64_t /*now_ns*/) : options_(options) {
  double start = 0;
  if (options.initial_angle_deg) {
    start = *options.initial_angle_deg;
  } else {
    std::mt19937_64 rng(options.seed * 0x9e3779b97f4a7c15ull + 0x5741u);
    start = std::uniform_real_distribution<double>(-20.0, 20.0)(rng);
  }
  motor_ = start;
  output_ = start;
  counter_offset_deg_ = start;  // the step count reads 0 at power-up
  target_deg_ = 0;
}

std::vector<StageModel::Phase> StageModel::trapezoid(double distance, double speed) const {
  const double d = std::abs(distance);
  const double s = distance >= 0 ? 1.0 : -1.0;
  const double a = options_.accel_deg_s2;
  if (d < 1e-12) return {};
  if (d >= speed * speed / a) {
    const double ta = speed / a;
    const double tc = (d - speed * speed / a) / speed;
    return {{ta, s * a}, {tc, 0.0}, {ta, -s * a}};
  }
  const double ta = std::sqrt(d / a);
  return {{ta, s * a}, {ta, -s * a}};
}

StageModel::Kinematics StageModel::evaluate(int64_t now_ns) const {
  if (!motion_) return {motor_, 0.0, output_};
  const Motion& m = *motion_;
  double t = std::max<int64_t>(0, std::min(now_ns, m.end_ns) - m.t0_ns) * 1e-9;
  Kinematics k{m.p0, m.v0, m.out0};
  const double half = options_.backlash_deg / 2;
  for (const Phase& ph : m.phases) {
    const double dt = std::min(t, ph.duration_s);
    k.p += k.v * dt + 0.5 * ph.accel * dt * dt;
    k.v += ph.accel * dt;
    // Within one phase the motor moves one way, so clamping at the phase's end is exact.
    k.out = std::clamp(k.out, k.p - half, k.p + half);
    t -= dt;
    if (t <= 0) break;
  }
  if (now_ns >= m.end_ns) k.v = 0;
  return k;
}

void StageModel::begin(int64_t now_ns, std::vector<Phase> phases, EndKind end_kind, bool homing) {
  const Kinematics k = evaluate(now_ns);
  Motion m;
  m.t0_ns = now_ns;
  m.p0 = k.p;
  m.v0 = k.v;
  m.out0 = k.out;
  m.end_kind = end_kind;
  m.homing = homing;
  double total = 0;
  for (const Phase& ph : phases) total += ph.duration_s;

  // Truncate at the first limit switch crossed, or at the injected stall.
  double end_s = total;
  double p = m.p0, v = m.v0, elapsed = 0;
  for (const Phase& ph : phases) {
    for (const auto& [limit, which] : {std::pair{options_.hard_min_deg, firmware::kFlagHardLimitMin},
                                       std::pair{options_.hard_max_deg, firmware::kFlagHardLimitMax}}) {
      // Only a switch ahead counts: moving away from a pressed switch is allowed.
      const bool toward = (which == firmware::kFlagHardLimitMin) ? (v < 0 || (v == 0 && ph.accel < 0))
                                                                  : (v > 0 || (v == 0 && ph.accel > 0));
      if (!toward) continue;
      if (auto t = first_crossing(p, v, ph.accel, ph.duration_s, limit); t && elapsed + *t < end_s) {
        end_s = elapsed + *t;
        m.end_kind = EndKind::kLimitHit;
        m.limit_which = static_cast<uint8_t>(which);
      }
    }
    p += v * ph.duration_s + 0.5 * ph.accel * ph.duration_s * ph.duration_s;
    v += ph.accel * ph.duration_s;
    elapsed += ph.duration_s;
  }
  if (stall_fraction_ && total > 0) {
    const double at = total * std::clamp(*stall_fraction_, 0.0, 1.0);
    if (at < end_s) {
      end_s = at;
      m.end_kind = EndKind::kStall;
    }
    stall_fraction_.reset();
  }
  // Keep only the phases up to end_s: the motor stops dead there (switch cut, stall).
  double left = end_s;
  for (Phase& ph : phases) {
    if (left <= 0) break;
    Phase cut = ph;
    cut.duration_s = std::min(ph.duration_s, left);
    m.phases.push_back(cut);
    left -= cut.duration_s;
  }
  m.end_ns = now_ns + static_cast<int64_t>(std::llround(end_s * 1e9));
  motion_ = m;
}

void StageModel::start_move(double target_deg, int64_t now_ns) {
  advance(now_ns);
  target_deg_ = target_deg;
  const double motor_target = target_deg + counter_offset_deg_;
  begin(now_ns, trapezoid(motor_target - motor_, options_.max_speed_deg_s), EndKind::kReached, false);
}

void StageModel::start_home(int64_t now_ns) {
  advance(now_ns);
  // Back off below the switch (fast), then approach it in + at the homing speed, so the gear
  // lash is always taken up the same way.
  const double backoff_to = -options_.homing_backoff_deg;
  std::vector<Phase> phases;
  if (motor_ > backoff_to) phases = trapezoid(backoff_to - motor_, options_.max_speed_deg_s);
  const double from = motor_ > backoff_to ? backoff_to : motor_;
  for (const Phase& ph : trapezoid(0.0 - from, options_.homing_speed_deg_s)) phases.push_back(ph);
  target_deg_ = 0;
  begin(now_ns, std::move(phases), EndKind::kHomed, true);
}

bool StageModel::stop(int64_t now_ns) {
  advance(now_ns);
  if (!motion_) return false;
  const Kinematics k = evaluate(now_ns);
  const double a = options_.accel_deg_s2;
  std::vector<Phase> phases;
  if (std::abs(k.v) > 1e-12) phases.push_back({std::abs(k.v) / a, k.v > 0 ? -a : a});
  begin(now_ns, std::move(phases), EndKind::kStopped, false);
  target_deg_ = (evaluate(motion_->end_ns).p) - counter_offset_deg_;
  return true;
}

std::optional<StageModel::Event> StageModel::advance(int64_t now_ns) {
  if (!motion_ || now_ns < motion_->end_ns) return std::nullopt;
  const Kinematics k = evaluate(motion_->end_ns);
  Event e;
  e.kind = motion_->end_kind;
  e.at_ns = motion_->end_ns;
  e.limit_which = motion_->limit_which;
  motor_ = k.p;
  output_ = k.out;
  if (e.kind == EndKind::kHomed) {
    counter_offset_deg_ = 0;  // the home switch is 0 of the homed frame
    homed_ = true;
  }
  if (e.kind == EndKind::kReached) motor_ = target_deg_ + counter_offset_deg_;  // land exactly on the step
  motion_.reset();
  e.position_deg = motor_ - counter_offset_deg_;
  return e;
}

std::optional<int64_t> StageModel::next_event_ns() const {
  if (!motion_) return std::nullopt;
  return motion_->end_ns;
}

double StageModel::position_deg(int64_t now_ns) const { return evaluate(now_ns).p - counter_offset_deg_; }
double StageModel::true_angle_deg(int64_t now_ns) const { return evaluate(now_ns).out; }
double StageModel::true_motor_deg(int64_t now_ns) const { return evaluate(now_ns).p; }
bool StageModel::at_hard_min(int64_t now_ns) const { return evaluate(now_ns).p <= options_.hard_min_deg + kLimitEpsilonDeg; }
bool StageModel::at_hard_max(int64_t now_ns) const { return evaluate(now_ns).p >= options_.hard_max_deg - kLimitEpsilonDeg; }

}  // namespace fro::sim
