#include "sim/firmware/sim_clock.h"

#include <thread>

namespace fro::sim {

void ManualClock::wait_until(int64_t t_ns) {
  int64_t now = now_.load(std::memory_order_acquire);
  while (now < t_ns && !now_.compare_exchange_weak(now, t_ns, std::memory_order_acq_rel)) {
  }
}

RealTimeClock::RealTimeClock(double speedup) : start_(std::chrono::steady_clock::now()), speedup_(speedup > 0 ? speedup : 1.0) {}

int64_t RealTimeClock::now_ns() const {
  const auto real = std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::steady_clock::now() - start_).count();
  return static_cast<int64_t>(static_cast<double>(real) * speedup_);
}

void RealTimeClock::wait_until(int64_t t_ns) {
  const int64_t remaining = t_ns - now_ns();
  if (remaining <= 0) return;
  std::this_thread::sleep_for(std::chrono::nanoseconds(static_cast<int64_t>(static_cast<double>(remaining) / speedup_)));
}

}  // namespace fro::sim
