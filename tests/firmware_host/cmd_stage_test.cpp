// `fro stage` end to end against the simulated firmware: one JSON object on stdout, errors on
// stderr with exit 1. Skips when the fro executable has not been built.
#include <gtest/gtest.h>

#include <sys/wait.h>

#include <array>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>

#include <nlohmann/json.hpp>

namespace {

struct CommandRun {
  int exit_code = -1;
  std::string out;
};

std::string fro_path() {
  const char* dir = std::getenv("FRO_BIN_DIR");
  return std::string(dir ? dir : FRO_BINARY_DIR "/bin") + "/fro";
}

CommandRun run(const std::string& args) {
  CommandRun r;
  const std::string cmd = fro_path() + " " + args + " 2>/dev/null";
  FILE* p = popen(cmd.c_str(), "r");
  if (!p) return r;
  std::array<char, 4096> buf;
  size_t n;
  while ((n = fread(buf.data(), 1, buf.size(), p)) > 0) r.out.append(buf.data(), n);
  const int status = pclose(p);
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return r;
}

class FroStage : public ::testing::Test {
 protected:
  void SetUp() override {
    if (!std::filesystem::exists(fro_path())) GTEST_SKIP() << fro_path() << " is not built (build the `fro` target)";
  }
};

TEST_F(FroStage, MoveOnTheSimPrintsOneJsonObject) {
  CommandRun r = run("stage --device sim: move 5 --home --json");
  ASSERT_EQ(r.exit_code, 0) << r.out;
  nlohmann::json j = nlohmann::json::parse(r.out);  // throws (fails the test) if not exactly one object
  EXPECT_EQ(j["class"], "STAGE");
  EXPECT_EQ(j["clock"], "simulated");
  EXPECT_EQ(j["move"]["outcome"], "reached");
  EXPECT_DOUBLE_EQ(j["move"]["end_deg"].get<double>(), 5.0);
  EXPECT_NEAR(j["move"]["duration_s"].get<double>(), 0.5, 1e-3);
  EXPECT_TRUE(j["status"]["homed"].get<bool>());
  EXPECT_EQ(j["home"]["outcome"], "homed");
}

TEST_F(FroStage, StatusHomeAndErrors) {
  CommandRun st = run("stage --device sim: status --json");
  ASSERT_EQ(st.exit_code, 0);
  EXPECT_FALSE(nlohmann::json::parse(st.out)["status"]["homed"].get<bool>());
  CommandRun unhomed = run("stage --device sim: move 5 --json");
  EXPECT_EQ(unhomed.exit_code, 1);
  EXPECT_TRUE(unhomed.out.empty());  // nothing on stdout on failure
  EXPECT_EQ(run("stage --device sim: move 70 --home --json").exit_code, 1);  // soft limit
  EXPECT_EQ(run("stage --device sim: jump --json").exit_code, 1);
  EXPECT_EQ(run("stage --device sim: move --json").exit_code, 1);
  EXPECT_EQ(run("stage --device usb:1209:00ff status --json").exit_code, 1);  // absent
}

}  // namespace
