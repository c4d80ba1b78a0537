#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

#include "calib/color_calibration.h"
#include "core/json_fields.h"
#include "rig/config.h"
#include "rig/rig.h"
#include "sim/firmware/sim_firmware.h"
#include "sim/rig.h"

namespace fro::rig {
namespace {

nlohmann::json default_json() { return *parse_json(default_config_text(), "default"); }

Status parse(const nlohmann::json& j) { return parse_rig_config(j, "rig.json", "/etc/fro").status(); }

TEST(RigConfig, EmbeddedDefaultIsTheSimulatedSystem2) {
  RigConfig c = default_config();
  ASSERT_EQ(c.layers.size(), 2u);
  EXPECT_DOUBLE_EQ(c.layers[0].depth_d, 1.0);
  EXPECT_DOUBLE_EQ(c.layers[1].depth_d, 0.4);
  EXPECT_EQ(c.layers[0].panel, "sim:0");
  EXPECT_EQ(c.camera.uri, "sim:");
  EXPECT_TRUE(c.uses_sim());
  EXPECT_FALSE(c.network.has_value());
  EXPECT_EQ(c.layer_stack().layers.size(), 2u);
  // Round trip: what to_json writes parses back to the same thing.
  Result<RigConfig> again = parse_rig_config(to_json(c), "roundtrip", ".");
  ASSERT_TRUE(again.ok()) << again.status().to_string();
  EXPECT_EQ(to_json(*again), to_json(c));
}

TEST(RigConfig, ErrorsNameTheFileAndTheField) {
  auto j = default_json();
  j["layers"][1]["depth_d"] = -1;
  Status s = parse(j);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("rig.json"), std::string::npos) << s.message();
  EXPECT_NE(s.message().find("layers[1].depth_d"), std::string::npos) << s.message();

  j = default_json();
  j["camera"]["exposre_us"] = 100;
  s = parse(j);
  EXPECT_NE(s.message().find("camera.exposre_us: unknown key"), std::string::npos) << s.message();

  j = default_json();
  j["solver"]["method"] = "magic";
  EXPECT_NE(parse(j).message().find("solver.method"), std::string::npos);

  j = default_json();
  j["stream"]["start"] = "warm";
  EXPECT_NE(parse(j).message().find("stream.start"), std::string::npos) << parse(j).message();
  j["stream"]["start"] = "previous";
  EXPECT_TRUE(parse(j).ok());
  j["stream"]["targets"] = "traced";
  EXPECT_NE(parse(j).message().find("stream.targets"), std::string::npos) << parse(j).message();

  j = default_json();
  j["layers"][0]["panel"] = "nocolon";
  EXPECT_NE(parse(j).message().find("layers[0].panel"), std::string::npos);

  j = default_json();
  j["layers"] = nlohmann::json::array();
  EXPECT_NE(parse(j).message().find("layers"), std::string::npos);

  j = default_json();
  j["schema"] = 99;
  EXPECT_NE(parse(j).message().find("newer"), std::string::npos);

  j = default_json();
  j["layers"][0]["res"] = {700.5, 350};
  EXPECT_FALSE(parse(j).ok());
}

TEST(RigConfig, NetworkIsLoopbackOnlyWithAToken) {
  auto j = default_json();
  j["network"] = {{"host", "0.0.0.0"}, {"port", 7777}, {"token", "0123456789abcdef"}};
  EXPECT_NE(parse(j).message().find("loopback"), std::string::npos);
  j["network"] = {{"host", "127.0.0.1"}, {"port", 7777}};
  EXPECT_NE(parse(j).message().find("network.token"), std::string::npos);
  j["network"] = {{"host", "127.0.0.1"}, {"port", 7777}, {"token", "short"}};
  EXPECT_FALSE(parse(j).ok());
  j["network"] = {{"host", "127.0.0.1"}, {"port", 7777}, {"token", "0123456789abcdef"}};
  Result<RigConfig> c = parse_rig_config(j, "rig.json", ".");
  ASSERT_TRUE(c.ok()) << c.status().to_string();
  ASSERT_TRUE(c->network);
  EXPECT_EQ(c->network->port, 7777);
}

TEST(RigConfig, RelativeCalibrationFileIsResolvedAgainstTheConfigFolder) {
  auto j = default_json();
  j["calibration_file"] = "cal/rig.json";
  Result<RigConfig> c = parse_rig_config(j, "rig.json", "/etc/fro");
  ASSERT_TRUE(c.ok());
  EXPECT_EQ(c->calibration_file, "/etc/fro/cal/rig.json");
  j["calibration_file"] = "/var/lib/fro/cal.json";
  EXPECT_EQ(parse_rig_config(j, "rig.json", "/etc/fro")->calibration_file, "/var/lib/fro/cal.json");
}

TEST(RigConfig, PresetSetsTheSolverDefaultsAndFieldsOverrideThem) {
  auto j = default_json();
  j["solver"] = {{"preset", "quality"}};
  Result<RigConfig> q = parse_rig_config(j, "rig.json", ".");
  ASSERT_TRUE(q.ok());
  EXPECT_EQ(q->solver.model, "exact");
  EXPECT_EQ(q->solver.iterations, 100);
  j["solver"] = {{"preset", "quality"}, {"iters", 20}};
  EXPECT_EQ(parse_rig_config(j, "rig.json", ".")->solver.iterations, 20);
}

TEST(RigConfig, LoadReadsAFileAndRefusesAMissingOne) {
  const auto dir = std::filesystem::temp_directory_path() / ("fro-rig-test-" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  {
    std::ofstream(dir / "rig.json") << default_config_text();
  }
  Result<RigConfig> c = load_rig_config((dir / "rig.json").string());
  ASSERT_TRUE(c.ok()) << c.status().to_string();
  EXPECT_EQ(c->source, (dir / "rig.json").string());
  EXPECT_FALSE(load_rig_config((dir / "absent.json").string()).ok());
  {
    std::ofstream(dir / "bad.json") << "{\"layers\": [";
  }
  Result<RigConfig> bad = load_rig_config((dir / "bad.json").string());
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.status().code(), ErrorCode::kParse);
  std::filesystem::remove_all(dir);
}

TEST(Rig, OpensTheSimulatedRigByUri) {
  RigConfig c = default_config();
  c.stage.home_on_open = false;  // keep the test fast
  Result<std::unique_ptr<Rig>> rig = Rig::open(c);
  ASSERT_TRUE(rig.ok()) << rig.status().to_string();
  EXPECT_EQ((*rig)->panels().size(), 2u);
  EXPECT_TRUE((*rig)->has_stage());
  ASSERT_NE((*rig)->sim(), nullptr);
  calib::RigIo io = (*rig)->rig_io();
  EXPECT_TRUE(calib::validate(io).ok()) << calib::validate(io).to_string();
  EXPECT_EQ(io.panels.size(), 2u);

  // The camera's cable: unplugged, it answers Disconnected; plugged back, it works again.
  ASSERT_NE((*rig)->sim_camera_cable(), nullptr);
  (*rig)->sim_camera_cable()->set_plugged(false);
  EXPECT_EQ((*rig)->camera().start().code(), ErrorCode::kDisconnected);
  EXPECT_FALSE((*rig)->reopen_camera().ok());
  (*rig)->sim_camera_cable()->set_plugged(true);
  EXPECT_TRUE((*rig)->camera().start().ok());
  EXPECT_TRUE((*rig)->camera().stop().ok());
}

TEST(Rig, UnknownSchemeIsNamed) {
  RigConfig c = default_config();
  c.camera.uri = "gopher:cam";
  Result<std::unique_ptr<Rig>> rig = Rig::open(c);
  ASSERT_FALSE(rig.ok());
  EXPECT_NE(rig.status().message().find("gopher"), std::string::npos) << rig.status().message();
}

// A camera keeps its region between sessions, and the axis calibration leaves a central window set.
// The RigIo the rig binds must state the whole sensor, or every later calibration and photograph
// sees only that window: the colour calibration then found 54 of its 546 dots (the bug this pins).
TEST(Rig, CalibrationsAfterACroppedCaptureSeeTheWholeSensor) {
  RigConfig c = default_config();
  c.sim = "seed=1";
  c.sim_stage_speedup = 100;  // homing and the move to 0 deg in a fraction of a second
  Result<std::unique_ptr<Rig>> rig = Rig::open(c);
  ASSERT_TRUE(rig.ok()) << rig.status().to_string();
  capture::CameraSettings window;
  window.region = cv::Rect(480, 200, 320, 320);  // what calib's axis calibration leaves behind
  ASSERT_TRUE((*rig)->camera().configure(window).ok());

  calib::RigIo io = (*rig)->rig_io();
  {
    Result<calib::RigSession> session = calib::RigSession::open(io);
    ASSERT_TRUE(session.ok()) << session.status().to_string();
    Result<cv::Mat> frame = session->capture_mean(1);
    ASSERT_TRUE(frame.ok()) << frame.status().to_string();
    EXPECT_EQ(frame->size(), cv::Size(c.camera.width_px, c.camera.height_px));
  }

  calib::ColorCalibrationOptions options;
  Result<calib::ColorCalibrationReport> rep = calib::calibrate_color(io, options);
  ASSERT_TRUE(rep.ok()) << rep.status().to_string();
  const int grid_dots = options.dots.area() * 3 * static_cast<int>(c.layers.size());
  EXPECT_EQ(rep->calibration.dots_detected, grid_dots);
  EXPECT_EQ(rep->dots_missing, 0);
  // The quality `fro calibrate color --rig sim` reaches on this seed (0.0023 px after the fit,
  // 0.003 px of measured fringe), with margin; the cropped captures gave no fringe figure at all.
  EXPECT_LT(rep->fit.residual_rms_after_px, 0.01);
  EXPECT_GT(rep->fringe_rms_measured_px, 0.0);
  EXPECT_LT(rep->fringe_rms_measured_px, 0.01);
  // Against the simulator's hidden truth: the correction undoes each channel's magnification.
  const sim::SimTruth& truth = (*rig)->sim()->truth();
  for (size_t j = 0; j < c.layers.size(); ++j) {
    for (size_t ch = 0; ch < 3; ++ch) {
      const auto& t = truth.layers[j].channel[ch];
      const auto& a = rep->calibration.layers[j].channels[ch];
      EXPECT_NEAR(a.scale[0], 1.0 / t.magnification_x, 1e-4) << "layer " << j << " channel " << ch;
      EXPECT_NEAR(a.scale[1], 1.0 / t.magnification_y, 1e-4) << "layer " << j << " channel " << ch;
    }
  }
}

}  // namespace
}  // namespace fro::rig
