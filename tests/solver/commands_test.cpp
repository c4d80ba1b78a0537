// The fro solve / render-retina / contrast / bench contract: one JSON object on stdout with the issue's
// keys, the folder's files, and errors on stderr with a non-zero exit and nothing on stdout.
#include <gtest/gtest.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

#include <nlohmann/json.hpp>

namespace {

namespace fs = std::filesystem;

std::string fro_binary() {
  const char* dir = std::getenv("FRO_BIN_DIR");
  return dir ? (fs::path(dir) / "fro").string() : std::string();
}

// Runs a command, returns stdout; *rc gets the exit status.
std::string run(const std::string& cmd, int* rc) {
  std::string out;
  FILE* p = popen((cmd + " 2>/dev/null").c_str(), "r");
  if (!p) {
    *rc = -1;
    return out;
  }
  char buf[4096];
  size_t n;
  while ((n = fread(buf, 1, sizeof buf, p)) > 0) out.append(buf, n);
  const int status = pclose(p);
  *rc = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return out;
}

class CommandsTest : public ::testing::Test {
 protected:
  void SetUp() override {
    bin_ = fro_binary();
    if (bin_.empty() || !fs::exists(bin_)) GTEST_SKIP() << "the fro executable is not built (FRO_BIN_DIR/fro)";
    dir_ = fs::temp_directory_path() / ("fro_commands_test_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  std::string scene() const { return std::string(FRO_SOURCE_DIR) + "/scenes/fig4/scene.json"; }
  std::string small() const {
    return " --layers-d 1.6,0.4 --layers-res 48x24 --retina-res 48x24 --gazes-deg -10:10:10 --pupil-samples 3 ";
  }
  std::string bin_;
  fs::path dir_;
};

TEST_F(CommandsTest, SolveWritesTheFolderAndReportsTheIssuesKeys) {
  int rc = 0;
  const std::string out = run(bin_ + " solve --scene " + scene() + small() +
                                  "--method fro --weights step --model exact --iters 3 --metrics-pupil-samples 3 --out " +
                                  dir_.string() + " --json",
                              &rc);
  ASSERT_EQ(rc, 0) << out;
  const auto j = nlohmann::json::parse(out);
  EXPECT_EQ(j["class"], "SOLVE");
  EXPECT_TRUE(j["time_s"].is_number());
  EXPECT_GT(j["peak_rss_mb"].get<double>(), 0);
  ASSERT_EQ(j["metrics"]["per_gaze"].size(), 3u);
  for (const char* k : {"gaze_deg", "psnr_db", "fpsnr_db", "ssim"}) EXPECT_TRUE(j["metrics"]["per_gaze"][0].contains(k)) << k;
  EXPECT_TRUE(j["metrics"]["worst_gaze_fpsnr_db"].is_number());
  EXPECT_TRUE(j["metrics"]["mean_fpsnr_db"].is_number());
  for (const char* f : {"layer_0.png", "layer_0_linear.png", "layer_1.png", "layer_1_linear.png", "solution.json"})
    EXPECT_TRUE(fs::exists(dir_ / f)) << f;

  // render-retina and contrast read the folder (rig from solution.json).
  const std::string r = run(bin_ + " render-retina --layers " + dir_.string() + " --gaze-deg 5 --focus-d 1.0 --pupil-samples 3 --out " +
                                (dir_ / "r.png").string() + " --json",
                            &rc);
  ASSERT_EQ(rc, 0);
  const auto rj = nlohmann::json::parse(r);
  EXPECT_EQ(rj["res"], nlohmann::json({48, 24}));
  EXPECT_EQ(rj["fov_deg"], nlohmann::json({38.0, 19.0}));
  EXPECT_TRUE(fs::exists(dir_ / "r.png"));
  const std::string c = run(bin_ + " contrast --scene " + scene() + " --layers " + dir_.string() +
                                " --retina-res 240x120 --pupil-samples 3 --focus-range-d 0:2:0.25 --out " + (dir_ / "c.png").string() + " --json",
                            &rc);
  ASSERT_EQ(rc, 0);
  const auto cj = nlohmann::json::parse(c);
  // The retina of the solve (48x24) is too coarse for the 1-2 cpd band: a clear error.
  EXPECT_TRUE(run(bin_ + " contrast --scene " + scene() + " --layers " + dir_.string() + " --pupil-samples 3 --json", &rc).empty());
  EXPECT_EQ(rc, 1);
  EXPECT_EQ(cj["class"], "CONTRAST");
  EXPECT_TRUE(cj["peak_d"].is_number());
  EXPECT_TRUE(fs::exists(dir_ / "c.png"));
}

TEST_F(CommandsTest, APresetSetsTheKnobsAndExplicitFlagsOverrideIt) {
  int rc = 0;
  const std::string out =
      run(bin_ + " solve --scene " + scene() + small() + "--preset realtime --iters 2 --metrics-pupil-samples 0 --out " + dir_.string() +
              " --json",
          &rc);
  ASSERT_EQ(rc, 0) << out;
  const auto j = nlohmann::json::parse(out);
  EXPECT_EQ(j["preset"]["preset"], "realtime");
  EXPECT_EQ(j["summary"]["model"], "fast");     // from the preset
  EXPECT_EQ(j["summary"]["solver"], "fista");   // from the preset
  EXPECT_EQ(j["summary"]["targets"], "fast");   // from the preset
  EXPECT_EQ(j["summary"]["iterations"], 2);     // --iters overrides the preset's 5
  // The default --adaptive auto reports its plan; --pupil-samples 3 caps what it may choose.
  ASSERT_TRUE(j["adaptive"].is_object());
  EXPECT_LE(j["adaptive"]["pupil_samples"].get<int>(), 3);
  EXPECT_FALSE(j["adaptive"]["focal_depths_d"].empty());
  const auto sol = nlohmann::json::parse(std::ifstream(dir_ / "solution.json"));
  EXPECT_EQ(sol["preset"]["preset"], "realtime");
}

TEST_F(CommandsTest, AdaptiveOffSolvesTheFullProblem) {
  int rc = 0;
  const std::string out = run(bin_ + " solve --scene " + scene() + small() + "--iters 2 --adaptive off --metrics-pupil-samples 0 --out " +
                                  dir_.string() + " --json",
                              &rc);
  ASSERT_EQ(rc, 0) << out;
  const auto j = nlohmann::json::parse(out);
  EXPECT_TRUE(j["adaptive"].is_null());
  EXPECT_TRUE(j["preset"].is_null());
  EXPECT_EQ(j["summary"]["model"], "exact");  // the defaults without a preset
  EXPECT_EQ(j["summary"]["solver"], "sart");
  for (const char* bad : {"--preset fastest", "--adaptive maybe"}) {
    EXPECT_TRUE(run(bin_ + " solve --scene " + scene() + small() + bad + " --out " + dir_.string() + " --json", &rc).empty()) << bad;
    EXPECT_EQ(rc, 1) << bad;
  }
}

TEST_F(CommandsTest, ErrorsGoToStderrWithNothingOnStdout) {
  int rc = 0;
  std::string out = run(bin_ + " solve --scene /nonexistent.json --out " + dir_.string() + " --json", &rc);
  EXPECT_EQ(rc, 1);
  EXPECT_TRUE(out.empty());
  EXPECT_FALSE(fs::exists(dir_ / "solution.json"));
  out = run(bin_ + " solve --scene " + scene() + small() + "--method nope --out " + dir_.string() + " --json", &rc);
  EXPECT_EQ(rc, 1);
  EXPECT_TRUE(out.empty());
  out = run(bin_ + " solve --scene " + scene() + " --layers-res 40000x20000 --retina-res 40000x20000 --out " + dir_.string() + " --json",
            &rc);
  EXPECT_EQ(rc, 1);  // resource_exhausted before any allocation
  EXPECT_TRUE(out.empty());
}

// A command that writes its results after minutes of work makes its output folder first: a missing
// folder is created, and one that cannot be (under a regular file) fails before the work, with
// nothing on stdout and nothing written.
TEST_F(CommandsTest, OutputFoldersAreMadeBeforeTheWork) {
  int rc = 0;
  const fs::path nested = dir_ / "a" / "b";
  std::string out = run("OMP_WAIT_POLICY=passive " + bin_ + " bench --case realtime --no-baseline --no-quality --targets fast " +
                            "--frames 2 --no-host-probe --out " + (nested / "bench.json").string() + " --json",
                        &rc);
  ASSERT_EQ(rc, 0);
  EXPECT_TRUE(fs::exists(nested / "bench.json"));
  EXPECT_EQ(nlohmann::json::parse(out), nlohmann::json::parse(std::ifstream(nested / "bench.json")));

  const fs::path blocker = dir_ / "a_file";
  std::ofstream(blocker) << "not a folder";
  out = run(bin_ + " bench --case realtime --no-baseline --no-quality --targets fast --frames 2 --no-host-probe --out " +
                (blocker / "bench.json").string() + " --json",
            &rc);
  EXPECT_EQ(rc, 1);
  EXPECT_TRUE(out.empty());
  const auto t0 = std::chrono::steady_clock::now();
  out = run(bin_ + " tradeoff --out-dir " + (blocker / "sub").string() + " --json", &rc);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_EQ(rc, 1);
  EXPECT_TRUE(out.empty());
  // The whole study takes over a minute; refused up front, the command ends at once.
  EXPECT_LT(seconds, 20.0);
}

// fro bench reports the host beside its figures: the OpenMP wait settings the run had (null where
// unset) and the fork-join's cost before and after the cases. A two-frame realtime case keeps it short.
TEST_F(CommandsTest, BenchReportsTheOpenMpWaitSettingsAndTheForkJoin) {
  int rc = 0;
  const std::string out = run("env -u GOMP_SPINCOUNT OMP_WAIT_POLICY=passive " + bin_ +
                                  " bench --case realtime --no-baseline --no-quality --targets fast --frames 2 --json",
                              &rc);
  ASSERT_EQ(rc, 0);
  const nlohmann::json j = nlohmann::json::parse(out);
  ASSERT_TRUE(j.contains("host")) << out;
  const nlohmann::json& omp = j["host"]["openmp"];
  EXPECT_EQ(omp["wait_policy"], "passive");
  EXPECT_TRUE(omp["spin_count"].is_null());
  EXPECT_GE(omp["threads"].get<int>(), 1);
  for (const char* when : {"before", "after"}) {
    const double us = j["host"][when]["parallel_region_us"].get<double>();
    EXPECT_GT(us, 0) << when;
    EXPECT_LT(us, 1e5) << when;
  }
}

}  // namespace
