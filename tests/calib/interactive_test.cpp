// The interactive mode: key decoding from terminal bytes, the aligner driven by a key script, and
// `fro calibrate axis --interactive` in a real terminal under tmux (skipped where tmux is absent).
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <deque>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <thread>

#include <gtest/gtest.h>

#include "calib/interactive.h"
#include "core/json_fields.h"
#include "tools/fro/calibrate_sim_rig.h"

namespace fro::calib {
namespace {

Key decode(const std::string& bytes) {
  std::deque<unsigned char> q(bytes.begin() + 1, bytes.end());
  return decode_key(static_cast<unsigned char>(bytes[0]), [&](std::chrono::milliseconds) -> std::optional<unsigned char> {
    if (q.empty()) return std::nullopt;
    unsigned char c = q.front();
    q.pop_front();
    return c;
  });
}

TEST(Interactive, DecodesTerminalKeys) {
  EXPECT_EQ(decode("\x1b[A"), Key::kUp);
  EXPECT_EQ(decode("\x1b[B"), Key::kDown);
  EXPECT_EQ(decode("\x1b[C"), Key::kRight);
  EXPECT_EQ(decode("\x1bOD"), Key::kLeft);
  EXPECT_EQ(decode("\x1b[1;2C"), Key::kShiftRight);
  EXPECT_EQ(decode("\x1b"), Key::kAbort);  // Esc alone
  EXPECT_EQ(decode("\r"), Key::kEnter);
  EXPECT_EQ(decode("\t"), Key::kToggleStep);
  EXPECT_EQ(decode("x"), Key::kOther);
}

TEST(Interactive, KeysMoveTheFrontCrossAndEnterAccepts) {
  sim::SimOptions so;
  so.seed = 5;
  auto b = bind_sim_rig(so, "sim");
  ASSERT_TRUE(b.ok());
  // At every angle: two fine steps right, Tab, one coarse step down, Enter.
  std::deque<Key> script;
  for (int i = 0; i < 3; ++i)
    for (Key k : {Key::kRight, Key::kRight, Key::kToggleStep, Key::kDown, Key::kEnter}) script.push_back(k);
  InteractiveAligner aligner([&]() -> Result<Key> {
    if (script.empty()) return Cancelled("script ran out");
    Key k = script.front();
    script.pop_front();
    return k;
  }, [](const std::string&) {});
  aligner.measure_each_move = false;
  AxisCalibrationOptions o;
  o.stage_angles_deg = {-15, 0, 15};
  o.frames_averaged = 1;
  o.camera_window_px = 256;
  o.fit.max_axis_std_mm = 100;  // the person here is a script: the fit only has to run
  o.measure_depths = false;
  auto rep = calibrate_axis((*b)->io, o, aligner);
  ASSERT_TRUE(rep.ok()) << rep.status().to_string();
  EXPECT_EQ(rep->calibration.method, "cross_marks_interactive");
  EXPECT_TRUE(script.empty());
  for (const auto& m : rep->calibration.measurements) EXPECT_EQ(m.loop_steps, 3);
  // Esc aborts.
  std::deque<Key> esc = {Key::kLeft, Key::kAbort};
  InteractiveAligner aborting([&]() -> Result<Key> {
    Key k = esc.front();
    esc.pop_front();
    return k;
  }, [](const std::string&) {});
  aborting.measure_each_move = false;
  auto aborted = calibrate_axis((*b)->io, o, aborting);
  EXPECT_EQ(aborted.status().code(), ErrorCode::kCancelled);
}

std::string run(const std::string& cmd) {
  std::string out;
  FILE* p = ::popen(cmd.c_str(), "r");
  if (!p) return out;
  char buf[512];
  while (size_t n = std::fread(buf, 1, sizeof buf, p)) out.append(buf, n);
  ::pclose(p);
  return out;
}

TEST(Interactive, RunsInATerminalUnderTmux) {
  if (std::system("command -v tmux > /dev/null 2>&1") != 0) GTEST_SKIP() << "tmux is not installed";
  const char* bin = std::getenv("FRO_BIN_DIR");
  const std::string fro = std::string(bin ? bin : FRO_BINARY_DIR "/bin") + "/fro";
  if (!std::filesystem::exists(fro)) GTEST_SKIP() << "the fro executable is not built (" << fro << ")";
  const std::string session = "fro_calib_" + std::to_string(::getpid());
  const std::string out = (std::filesystem::temp_directory_path() / (session + ".json")).string();
  const std::string done = out + ".done";
  std::filesystem::remove(out);
  std::filesystem::remove(done);
  const std::string cmd = fro + " calibrate axis --rig sim:seed=2 --interactive --angles=-15,0,15 --frames 1 --json > " + out +
                          "; echo $? > " + done;
  ASSERT_EQ(std::system(("tmux new-session -d -s " + session + " -x 200 -y 20 '" + cmd + "'").c_str()), 0);
  auto send = [&](const std::string& keys) { return std::system(("tmux send-keys -t " + session + " " + keys).c_str()); };
  auto wait_for = [&](const std::string& text) {
    for (int i = 0; i < 300; ++i) {
      if (run("tmux capture-pane -p -t " + session).find(text) != std::string::npos) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    return false;
  };
  for (int angle = 1; angle <= 3; ++angle) {
    ASSERT_TRUE(wait_for("angle " + std::to_string(angle) + "/3")) << run("tmux capture-pane -p -t " + session);
    send("Right Right Enter");
  }
  for (int i = 0; i < 300 && !std::filesystem::exists(done); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  std::system(("tmux kill-session -t " + session + " 2>/dev/null").c_str());
  ASSERT_TRUE(std::filesystem::exists(done));
  std::ifstream rc(done), js(out);
  std::stringstream text;
  text << js.rdbuf();
  int code = -1;
  rc >> code;
  ASSERT_EQ(code, 0) << text.str();
  auto j = parse_json(text.str(), "fro output");
  ASSERT_TRUE(j.ok()) << text.str();
  EXPECT_EQ((*j)["class"], "CALIBRATE_AXIS");
  EXPECT_EQ((*j)["method"], "cross_marks_interactive");
  for (const auto& m : (*j)["measurements"]) EXPECT_EQ(m["loop_steps"], 2);
  std::filesystem::remove(out);
  std::filesystem::remove(done);
}

}  // namespace
}  // namespace fro::calib
