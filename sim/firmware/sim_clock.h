// The simulated firmware's clock. Tests use ManualClock: waiting jumps time forward at once, so a
// 10 s homing runs in microseconds and every run is the same. The daemon uses RealTimeClock.
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>

namespace fro::sim {

class SimClock {
 public:
  virtual ~SimClock() = default;
  virtual int64_t now_ns() const = 0;
  // Returns once now_ns() >= t_ns. The manual clock moves itself there; the real one sleeps.
  virtual void wait_until(int64_t t_ns) = 0;
  // True when waiting costs no real time (lets waiters take one big step instead of small ones).
  virtual bool is_manual() const = 0;
};

class ManualClock final : public SimClock {
 public:
  explicit ManualClock(int64_t start_ns = 0) : now_(start_ns) {}
  int64_t now_ns() const override { return now_.load(std::memory_order_acquire); }
  void wait_until(int64_t t_ns) override;
  bool is_manual() const override { return true; }
  void advance(std::chrono::nanoseconds dt) { wait_until(now_ns() + dt.count()); }

 private:
  std::atomic<int64_t> now_;
};

// steady_clock since construction, optionally sped up (speedup 10: one real second is ten
// simulated seconds), so emulator runs over real USB timing finish sooner.
class RealTimeClock final : public SimClock {
 public:
  explicit RealTimeClock(double speedup = 1.0);
  int64_t now_ns() const override;
  void wait_until(int64_t t_ns) override;
  bool is_manual() const override { return false; }

 private:
  std::chrono::steady_clock::time_point start_;
  double speedup_;
};

}  // namespace fro::sim
