#include "core/host_probe.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <fstream>
#include <map>
#include <sstream>
#include <string>

namespace fro {
namespace {

TEST(HostProbe, RefusesBadOptionsNamingTheField) {
  HostProbeOptions o;
  o.fma_seconds = 0;
  Status s = validate(o);
  EXPECT_EQ(s.code(), ErrorCode::kInvalidArgument);
  EXPECT_NE(s.message().find("fma_seconds"), std::string::npos) << s.message();
  o.fma_seconds = std::nan("");
  EXPECT_FALSE(probe_host(o).ok());
  o = {};
  o.read_bytes = 1000;
  s = validate(o);
  EXPECT_NE(s.message().find("read_bytes"), std::string::npos) << s.message();
  o = {};
  o.read_passes = 0;
  EXPECT_NE(validate(o).message().find("read_passes"), std::string::npos);
  o = {};
  o.chase_bytes = 4096;
  EXPECT_NE(validate(o).message().find("chase_bytes"), std::string::npos);
  o = {};
  o.chase_loads = 10;
  EXPECT_NE(validate(o).message().find("chase_loads"), std::string::npos);
  o = {};
  o.parallel_regions = 0;
  EXPECT_NE(validate(o).message().find("parallel_regions"), std::string::npos);
}

// The rates are what the host gives, so only their shape is checked: finite and positive, every
// thread at least as fast as none, and a probe that takes about the time it was given (a compiler
// that dropped the multiply-add chains would report a rate near infinity in no time). The lower
// bounds leave room for valgrind, which runs the multiply-adds at about 0.035 GFLOP/s.
TEST(HostProbe, MeasuresFiniteRatesInAboutTheTimeGiven) {
  HostProbeOptions o;
  o.fma_seconds = 0.02;
  o.read_bytes = std::size_t{4} << 20;
  o.chase_bytes = std::size_t{1} << 20;
  o.chase_loads = std::size_t{1} << 16;
  Result<HostProbe> r = probe_host(o);
  ASSERT_TRUE(r.ok()) << r.status().to_string();
  EXPECT_GE(r->threads, 1);
  EXPECT_TRUE(std::isfinite(r->fma_gflops_one_thread));
  EXPECT_GT(r->fma_gflops_one_thread, 1e-3);
  EXPECT_LT(r->fma_gflops_one_thread, 1e4);
  EXPECT_GT(r->fma_gflops_all_threads, 1e-3);
  EXPECT_TRUE(std::isfinite(r->read_gbps_one_thread));
  EXPECT_GT(r->read_gbps_one_thread, 0.01);
  // A dependent load takes at least a cycle and, even from memory on a busy host, well under 10 us.
  EXPECT_GT(r->chase_ns, 0.1);
  EXPECT_LT(r->chase_ns, 1e4);
  EXPECT_GE(r->seconds, 2 * o.fma_seconds);
  // A fork-join takes more than a nanosecond and, even with a sleeping vCPU woken through the
  // hypervisor (about 100 us) or under valgrind, well under 100 ms.
  EXPECT_GE(r->parallel_threads, 1);
  EXPECT_GT(r->parallel_region_us, 1e-3);
  EXPECT_LT(r->parallel_region_us, 1e5);
}

// The wait settings are the environment's, read at the probe: set, they come back verbatim; unset,
// empty. (libgomp read them when it loaded; this checks the report, not the runtime.)
TEST(HostProbe, ReportsTheOpenMpWaitSettingsOfTheEnvironment) {
  const char* policy = std::getenv("OMP_WAIT_POLICY");
  const char* spin = std::getenv("GOMP_SPINCOUNT");
  const std::string saved_policy = policy ? policy : "", saved_spin = spin ? spin : "";
  setenv("OMP_WAIT_POLICY", "passive", 1);
  unsetenv("GOMP_SPINCOUNT");
  OpenMpWaitSettings w = openmp_wait_settings();
  EXPECT_EQ(w.wait_policy, "passive");
  EXPECT_EQ(w.spin_count, "");
  setenv("GOMP_SPINCOUNT", "100000", 1);
  w = openmp_wait_settings();
  EXPECT_EQ(w.spin_count, "100000");
  if (policy) setenv("OMP_WAIT_POLICY", saved_policy.c_str(), 1); else unsetenv("OMP_WAIT_POLICY");
  if (spin) setenv("GOMP_SPINCOUNT", saved_spin.c_str(), 1); else unsetenv("GOMP_SPINCOUNT");
}

// The first processor's "key : value" lines of /proc/cpuinfo; empty where there is none.
std::map<std::string, std::string> first_cpuinfo() {
  std::map<std::string, std::string> out;
  std::ifstream in("/proc/cpuinfo");
  std::string line;
  while (std::getline(in, line) && !line.empty()) {
    const size_t colon = line.find(':');
    if (colon == std::string::npos) continue;
    std::string key = line.substr(0, colon), value = colon + 1 < line.size() ? line.substr(colon + 2) : "";
    key.erase(key.find_last_not_of(" \t") + 1);
    out[key] = value;
  }
  return out;
}

bool has_flag(const std::string& flags, const std::string& flag) {
  std::istringstream words(flags);
  for (std::string w; words >> w;)
    if (w == flag) return true;
  return false;
}

// CPUID against what the kernel read from the same instruction: vendor, family, model, stepping,
// brand, and the vector flags the kernel reports only where the OS enabled them.
TEST(HostProbe, NamesTheProcessorAsTheKernelDoes) {
#if !(defined(__x86_64__) || defined(__i386__))
  GTEST_SKIP() << "CPUID is an x86 instruction";
#else
  // valgrind answers CPUID with the processor it emulates (an Intel core), not the host's.
  const char* preload = std::getenv("LD_PRELOAD");
  if (preload && std::string(preload).find("vgpreload") != std::string::npos)
    GTEST_SKIP() << "under valgrind, CPUID names the emulated processor";
  const std::map<std::string, std::string> info = first_cpuinfo();
  if (!info.count("vendor_id") || !info.count("cpu family") || !info.count("model") || !info.count("flags"))
    GTEST_SKIP() << "no x86 /proc/cpuinfo to compare with";
  const CpuIdentity id = cpu_identity();
  EXPECT_EQ(id.vendor, info.at("vendor_id"));
  EXPECT_EQ(std::to_string(id.family), info.at("cpu family"));
  EXPECT_EQ(std::to_string(id.model), info.at("model"));
  if (info.count("stepping")) {
    EXPECT_EQ(std::to_string(id.stepping), info.at("stepping"));
  }
  if (info.count("model name")) {
    EXPECT_EQ(id.brand, info.at("model name"));
  }
  const std::string& flags = info.at("flags");
  EXPECT_EQ(id.avx2, has_flag(flags, "avx2"));
  EXPECT_EQ(id.fma, has_flag(flags, "fma"));
  EXPECT_EQ(id.avx512f, has_flag(flags, "avx512f"));
  HostProbeOptions o;  // small and quick: only the identity is checked here
  o.fma_seconds = 0.01;
  o.read_bytes = std::size_t{1} << 20;
  o.chase_bytes = std::size_t{64} << 10;
  o.chase_loads = 1024;
  Result<HostProbe> r = probe_host(o);
  ASSERT_TRUE(r.ok()) << r.status().to_string();
  EXPECT_EQ(r->cpu.vendor, id.vendor);
  EXPECT_EQ(r->cpu.family, id.family);
#endif
}

}  // namespace
}  // namespace fro
