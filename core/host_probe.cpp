#include "core/host_probe.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <utility>
#include <memory>
#include <new>
#include <string>
#include <thread>
#include <vector>

#if defined(__x86_64__) || defined(__i386__)
#include <cpuid.h>
#endif
#include <omp.h>

namespace fro {
namespace {

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// Eight floats in a register (GCC/Clang vector extension): the width of the solver's kernels.
typedef float Floats8 __attribute__((vector_size(32)));

// Eight independent chains of a = a m + c for about `seconds`: as many multiply-adds in flight as
// two pipes of four cycles' latency take, so the figure is the core's throughput, not its latency.
// Returns FLOP/s. The sum goes to a volatile so that the compiler keeps the chains.
double fma_rate(double seconds) {
  // Named variables, not an array: GCC kept an array of vectors in memory, and the loop then
  // measured store forwarding instead of the multiply-adds.
  Floats8 a0 = Floats8{} + 1.000f, a1 = Floats8{} + 1.001f, a2 = Floats8{} + 1.002f, a3 = Floats8{} + 1.003f;
  Floats8 a4 = Floats8{} + 1.004f, a5 = Floats8{} + 1.005f, a6 = Floats8{} + 1.006f, a7 = Floats8{} + 1.007f;
  const Floats8 m = Floats8{} + 0.999999f, c = Floats8{} + 1e-7f;
  constexpr long kRound = 1 << 16;  // iterations between clock reads
  long rounds = 0;
  const auto t0 = Clock::now();
  double elapsed = 0;
  do {
    for (long k = 0; k < kRound; ++k) {
      a0 = a0 * m + c, a1 = a1 * m + c, a2 = a2 * m + c, a3 = a3 * m + c;
      a4 = a4 * m + c, a5 = a5 * m + c, a6 = a6 * m + c, a7 = a7 * m + c;
    }
    ++rounds;
    elapsed = seconds_since(t0);
  } while (elapsed < seconds);
  volatile float sink = (a0 + a1 + a2 + a3 + a4 + a5 + a6 + a7)[0];
  (void)sink;
  return static_cast<double>(rounds) * kRound * 8 * 8 * 2 / elapsed;
}

}  // namespace

CpuIdentity cpu_identity() {
  CpuIdentity id;
#if defined(__x86_64__) || defined(__i386__)
  unsigned a = 0, b = 0, c = 0, d = 0;
  if (!__get_cpuid(0, &a, &b, &c, &d)) return id;
  const unsigned max_leaf = a;
  char vendor[13] = {};
  std::memcpy(vendor, &b, 4), std::memcpy(vendor + 4, &d, 4), std::memcpy(vendor + 8, &c, 4);
  id.vendor = vendor;
  unsigned leaf1_c = 0;
  if (max_leaf >= 1 && __get_cpuid(1, &a, &b, &c, &d)) {
    leaf1_c = c;
    const int base_family = static_cast<int>((a >> 8) & 0xf), base_model = static_cast<int>((a >> 4) & 0xf);
    id.family = base_family == 0xf ? base_family + static_cast<int>((a >> 20) & 0xff) : base_family;
    id.model = base_family == 0x6 || base_family == 0xf ? (static_cast<int>((a >> 16) & 0xf) << 4) + base_model : base_model;
    id.stepping = static_cast<int>(a & 0xf);
  }
  // AVX2 and AVX-512 count only where the OS saves their registers (XCR0), as the kernel's flags do.
  const bool osxsave = (leaf1_c >> 27) & 1;
  unsigned long long xcr0 = 0;
  if (osxsave) {
    unsigned lo = 0, hi = 0;
    __asm__ volatile("xgetbv" : "=a"(lo), "=d"(hi) : "c"(0));
    xcr0 = (static_cast<unsigned long long>(hi) << 32) | lo;
  }
  const bool ymm = (xcr0 & 0x6) == 0x6, zmm = ymm && (xcr0 & 0xe0) == 0xe0;
  id.fma = ymm && ((leaf1_c >> 12) & 1);
  if (max_leaf >= 7) {
    __cpuid_count(7, 0, a, b, c, d);
    id.avx2 = ymm && ((b >> 5) & 1);
    id.avx512f = zmm && ((b >> 16) & 1);
  }
  unsigned ext = 0;
  __cpuid(0x80000000u, ext, b, c, d);
  if (ext >= 0x80000004u) {
    char brand[49] = {};
    for (unsigned leaf = 0; leaf < 3; ++leaf) {
      unsigned r[4];
      __cpuid(0x80000002u + leaf, r[0], r[1], r[2], r[3]);
      std::memcpy(brand + 16 * leaf, r, 16);
    }
    std::string s = brand;
    s.erase(0, s.find_first_not_of(' '));
    s.erase(s.find_last_not_of(' ') + 1);
    id.brand = s;
  }
#endif
  return id;
}

Status validate(const HostProbeOptions& o) {
  if (!(std::isfinite(o.fma_seconds) && o.fma_seconds > 0 && o.fma_seconds <= 10))
    return InvalidArgument("host probe: fma_seconds must be in (0, 10], got " + std::to_string(o.fma_seconds));
  if (o.read_bytes < (std::size_t{1} << 20))
    return InvalidArgument("host probe: read_bytes must be at least 1 MiB, got " + std::to_string(o.read_bytes));
  if (o.read_passes < 1) return InvalidArgument("host probe: read_passes must be >= 1, got " + std::to_string(o.read_passes));
  if (o.chase_bytes < (std::size_t{64} << 10))
    return InvalidArgument("host probe: chase_bytes must be at least 64 KiB, got " + std::to_string(o.chase_bytes));
  if (o.chase_loads < 1024) return InvalidArgument("host probe: chase_loads must be >= 1024, got " + std::to_string(o.chase_loads));
  if (o.parallel_regions < 1)
    return InvalidArgument("host probe: parallel_regions must be >= 1, got " + std::to_string(o.parallel_regions));
  return Status::Ok();
}

OpenMpWaitSettings openmp_wait_settings() {
  auto env = [](const char* name) {
    const char* v = std::getenv(name);
    return v ? std::string(v) : std::string();
  };
  return {env("OMP_WAIT_POLICY"), env("GOMP_SPINCOUNT")};
}

Result<HostProbe> probe_host(const HostProbeOptions& o) {
  FRO_RETURN_IF_ERROR(validate(o));
  const auto t0 = Clock::now();
  HostProbe p;
  p.fma_gflops_one_thread = fma_rate(o.fma_seconds) / 1e9;

  p.threads = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  std::vector<double> rates(static_cast<size_t>(p.threads), 0.0);
  {
    std::vector<std::thread> workers;
    for (int t = 0; t < p.threads; ++t) workers.emplace_back([&rates, t, &o] { rates[static_cast<size_t>(t)] = fma_rate(o.fma_seconds); });
    for (std::thread& w : workers) w.join();
  }
  for (double r : rates) p.fma_gflops_all_threads += r / 1e9;

  // Streaming reads: the buffer is written first, so that its page faults (about 10 us a page on
  // the project's VMs) stay out of the figure.
  const size_t n = o.read_bytes / sizeof(float) / 32 * 32;
  std::unique_ptr<float[]> buffer(new (std::nothrow) float[n]);
  if (!buffer) return ResourceExhausted("host probe: cannot allocate the " + std::to_string(o.read_bytes) + "-byte read buffer");
  for (size_t i = 0; i < n; ++i) buffer[i] = static_cast<float>(i & 1023);
  Floats8 s0{}, s1{}, s2{}, s3{};
  const auto tr = Clock::now();
  for (int pass = 0; pass < o.read_passes; ++pass)
    for (size_t i = 0; i < n; i += 32) {
      Floats8 v0, v1, v2, v3;
      std::memcpy(&v0, &buffer[i], sizeof v0), std::memcpy(&v1, &buffer[i + 8], sizeof v1);
      std::memcpy(&v2, &buffer[i + 16], sizeof v2), std::memcpy(&v3, &buffer[i + 24], sizeof v3);
      s0 += v0, s1 += v1, s2 += v2, s3 += v3;
    }
  const double read_s = seconds_since(tr);
  volatile float sink = (s0 + s1 + s2 + s3)[0];
  (void)sink;
  p.read_gbps_one_thread = static_cast<double>(n) * sizeof(float) * o.read_passes / read_s / 1e9;
  buffer.reset();

  // Dependent loads: one cycle through every 64-byte line of the buffer in a random order (a fixed
  // seed), so that neither the prefetchers nor out-of-order execution hide the latency.
  const size_t lines = o.chase_bytes / 64;
  struct alignas(64) Line {
    std::uint32_t next;
  };
  std::unique_ptr<Line[]> chase(new (std::nothrow) Line[lines]);
  if (!chase) return ResourceExhausted("host probe: cannot allocate the " + std::to_string(o.chase_bytes) + "-byte chase buffer");
  std::vector<std::uint32_t> order(lines);
  for (size_t i = 0; i < lines; ++i) order[i] = static_cast<std::uint32_t>(i);
  std::uint64_t state = 0x9e3779b97f4a7c15ull;
  for (size_t i = lines - 1; i > 0; --i) {  // Fisher-Yates with a xorshift generator
    state ^= state << 13, state ^= state >> 7, state ^= state << 17;
    std::swap(order[i], order[state % (i + 1)]);
  }
  for (size_t i = 0; i < lines; ++i) chase[order[i]].next = order[(i + 1) % lines];
  std::uint32_t at = order[0];
  for (size_t i = 0; i < lines; ++i) at = chase[at].next;  // once around: the lines into the caches
  const auto tc = Clock::now();
  for (size_t i = 0; i < o.chase_loads; ++i) at = chase[at].next;
  p.chase_ns = seconds_since(tc) / static_cast<double>(o.chase_loads) * 1e9;
  volatile std::uint32_t end = at;
  (void)end;
  // Fork-joins: one region first, so that the team's threads exist before the timing starts.
  p.parallel_threads = omp_get_max_threads();
  std::vector<int> arrived(static_cast<size_t>(p.parallel_threads), 0);
  auto region = [&arrived] {
#pragma omp parallel
    arrived[static_cast<size_t>(omp_get_thread_num())] += 1;  // each thread its own slot: no race
  };
  region();
  const auto tp = Clock::now();
  for (int k = 0; k < o.parallel_regions; ++k) region();
  p.parallel_region_us = seconds_since(tp) / o.parallel_regions * 1e6;
  p.openmp = openmp_wait_settings();

  p.cpu = cpu_identity();
  p.seconds = seconds_since(t0);
  return p;
}

}  // namespace fro
