#include "core/host_probe.h"

#include <gtest/gtest.h>

#include <cmath>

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
}

// The rates are what the host gives, so only their shape is checked: finite and positive, every
// thread at least as fast as none, and a probe that takes about the time it was given (a compiler
// that dropped the multiply-add chains would report a rate near infinity in no time).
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
  EXPECT_GT(r->fma_gflops_one_thread, 0.1);
  EXPECT_LT(r->fma_gflops_one_thread, 1e4);
  EXPECT_GT(r->fma_gflops_all_threads, 0.1);
  EXPECT_TRUE(std::isfinite(r->read_gbps_one_thread));
  EXPECT_GT(r->read_gbps_one_thread, 0.01);
  // A dependent load takes at least a cycle and, even from memory on a busy host, well under 10 us.
  EXPECT_GT(r->chase_ns, 0.1);
  EXPECT_LT(r->chase_ns, 1e4);
  EXPECT_GE(r->seconds, 2 * o.fma_seconds);
}

}  // namespace
}  // namespace fro
