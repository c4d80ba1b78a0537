// How fast this host runs at the moment, measured in a fraction of a second: fused multiply-adds
// held in registers (on one thread, then on every hardware thread at once), streaming reads from
// memory, and dependent loads through a buffer the size of a solve's working set. Why: the benchmarks run on shared virtual machines whose speed moves by up to 1.8x within
// hours, with no steal time reported (docs/PERFORMANCE.md, "Session 14"). A benchmark figure with the
// host's state recorded beside it can be compared with one taken at another time.
#pragma once

#include <cstddef>
#include <string>

#include "core/status.h"

namespace fro {

struct HostProbeOptions {
  double fma_seconds = 0.1;                  // each of the two multiply-add measurements, > 0 and <= 10
  std::size_t read_bytes = std::size_t{64} << 20;  // the buffer the read measurement streams, >= 1 MiB
  int read_passes = 2;                       // passes over it, >= 1
  // The dependent-load measurement: a random cycle through this many bytes (>= 64 KiB), the size of
  // the solver's per-frame working set, which a quiet host keeps in its shared last-level cache.
  std::size_t chase_bytes = std::size_t{16} << 20;
  std::size_t chase_loads = std::size_t{1} << 22;  // loads timed, >= 1024
  int parallel_regions = 1000;  // empty OpenMP parallel regions timed back to back, >= 1
};
Status validate(const HostProbeOptions& options);

// Which processor the host is, from the CPUID instruction. Why: the project's VMs come from more
// than one processor generation (AMD family 26 where earlier sessions noted it, a slower family 25
// on 21 Dec 2026), and the rates alone do not say which one ran a figure. Under an emulator
// (valgrind) it names the processor the emulator presents.
struct CpuIdentity {
  std::string vendor;  // "AuthenticAMD", "GenuineIntel", ...; empty where CPUID is not available
  std::string brand;   // the processor's brand string (a VM may show a generic one)
  int family = 0;      // display family: base family, plus the extended family when the base is 15
  int model = 0;       // display model: with the extended model when the base family is 6 or 15
  int stepping = 0;
  bool avx2 = false, fma = false, avx512f = false;  // what the CPU offers and the OS has enabled
};
CpuIdentity cpu_identity();

// How the OpenMP runtime's threads wait, as the environment sets it: libgomp reads these variables
// once, when it loads, so they name the setting of the whole run. Empty where a variable is unset.
struct OpenMpWaitSettings {
  std::string wait_policy;  // OMP_WAIT_POLICY: "passive" sleeps at once, "active" spins
  std::string spin_count;   // GOMP_SPINCOUNT: how long a thread spins before it sleeps
};
OpenMpWaitSettings openmp_wait_settings();

struct HostProbe {
  double fma_gflops_one_thread = 0;   // single-precision FLOP/s (a multiply-add counts 2) / 1e9
  double fma_gflops_all_threads = 0;  // the same, summed over `threads` threads running at once
  int threads = 0;                    // std::thread::hardware_concurrency()
  double read_gbps_one_thread = 0;    // bytes read per second / 1e9, one thread
  double chase_ns = 0;                // mean time of one dependent load over chase_bytes
  // The mean wall time of one empty OpenMP parallel region of the default team, timed back to back:
  // what each of a frame's fork-joins costs before any work. Why: with OMP_WAIT_POLICY=passive the
  // family-25 VM of 21 Dec 2026 took about 100 us a region (its guest halt-polling is off, so waking
  // a sleeping vCPU goes through the hypervisor), where earlier VMs took 13-16 us; a realtime frame's
  // solve forks about 35 times (docs/PERFORMANCE.md, "Session 20").
  double parallel_region_us = 0;
  int parallel_threads = 0;           // the team's size, omp_get_max_threads()
  OpenMpWaitSettings openmp;
  double seconds = 0;                 // what the probe took, allocation included
  CpuIdentity cpu;                    // the processor that ran it
};

// Runs the five measurements one after another, and names the processor. InvalidArgument for bad
// options (naming the field); ResourceExhausted when the read buffer cannot be allocated.
Result<HostProbe> probe_host(const HostProbeOptions& options = {});

}  // namespace fro
