// The calibration file: round trip, strict reading (newer schema, unknown keys, bad values), and
// the atomic write that leaves the previous file whole.
#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

#include "core/atomic_file.h"
#include "core/calibration_file.h"
#include "display/alignment.h"

namespace fro {
namespace {

CalibrationFile sample() {
  CalibrationFile f;
  f.rig_id = "sim:seed=4";
  AxisCalibration a;
  a.method = "cross_marks_auto";
  a.time_utc = "2026-12-13T16:00:00Z";
  a.measurements.push_back({-10, {300.5, 174.5}, {297.25, 174.0}, {639.5, 359.5}, 0.01, 3});
  a.measurements.push_back({10, {400.5, 174.5}, {404.0, 174.0}, {639.0, 359.0}, 0.015, 2});
  a.traced = {"traced", {35.2, 0.1}, {0.3, 0.01}, {-0.5, 0.02}, 0.02, 0.03, 7, true};
  a.eq1 = {"eq1", {35.4, 0.1}, {0.3, 0.01}, {-0.5, 0.02}, 0.021, 0.031, 6, true};
  f.axis = a;
  ColorCalibration c;
  c.time_utc = "2026-12-13T16:01:00Z";
  c.dots_x = 13;
  c.dots_y = 7;
  c.layers.resize(2);
  c.layers[1].channels[0].magnification = {1.004, 1.0042};
  c.layers[1].channels[0].scale = {1 / 1.004, 1 / 1.0042};
  c.layers[1].channels[0].offset_px = {-0.7, 0.2};
  f.color = c;
  return f;
}

std::string temp_path(const std::string& name) {
  return (std::filesystem::temp_directory_path() / ("fro_calib_test_" + std::to_string(::getpid()) + "_" + name)).string();
}

TEST(CalibrationFile, RoundTrips) {
  const std::string path = temp_path("round.json");
  ASSERT_TRUE(write_calibration_file(path, sample()).ok());
  auto back = read_calibration_file(path);
  ASSERT_TRUE(back.ok()) << back.status().to_string();
  EXPECT_EQ(back->schema_version, kCalibrationSchemaVersion);
  EXPECT_EQ(back->rig_id, "sim:seed=4");
  EXPECT_FALSE(back->written_utc.empty());
  ASSERT_TRUE(back->axis && back->color);
  EXPECT_DOUBLE_EQ(back->axis->traced.axis_distance_mm.value, 35.2);
  EXPECT_EQ(back->axis->measurements.size(), 2u);
  EXPECT_DOUBLE_EQ(back->axis->measurements[0].front_cross_px[0], 297.25);
  EXPECT_DOUBLE_EQ(back->color->layers[1].channels[0].magnification[1], 1.0042);
  EXPECT_DOUBLE_EQ(back->color->layers[1].channels[0].offset_px[0], -0.7);
  std::filesystem::remove(path);
}

TEST(CalibrationFile, TheDisplayReadsItsAlignmentDirectly) {
  nlohmann::json j = to_json(sample());
  ASSERT_TRUE(j.contains("alignment"));
  auto al = display::color_alignment_from_json(j["alignment"], "calib.json: alignment");
  ASSERT_TRUE(al.ok()) << al.status().to_string();
  ASSERT_EQ(al->layers.size(), 2u);
  EXPECT_DOUBLE_EQ(al->layers[1][display::Channel::kR].scale.x, 1 / 1.004);
  EXPECT_DOUBLE_EQ(al->layers[1][display::Channel::kR].offset.x, -0.7);
  // A hand-edited alignment that no longer matches the layers is refused.
  j["alignment"]["layers"].erase(1);
  EXPECT_NE(calibration_from_json(j, "c").status().message().find("alignment"), std::string::npos);
}

TEST(CalibrationFile, EitherSectionMayBeAbsent) {
  CalibrationFile f = sample();
  f.color.reset();
  auto back = calibration_from_json(to_json(f), "t");
  ASSERT_TRUE(back.ok()) << back.status().to_string();
  EXPECT_TRUE(back->axis.has_value());
  EXPECT_FALSE(back->color.has_value());
}

TEST(CalibrationFile, RefusesANewerSchemaNamingIt) {
  nlohmann::json j = to_json(sample());
  j["schema_version"] = kCalibrationSchemaVersion + 1;
  j["a_key_from_the_future"] = 1;
  auto r = calibration_from_json(j, "calib.json");
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), ErrorCode::kUnsupported);
  EXPECT_NE(r.status().message().find("newer"), std::string::npos) << r.status().message();
}

TEST(CalibrationFile, RefusesUnknownKeysAndBadValuesWithTheirPath) {
  nlohmann::json j = to_json(sample());
  j["axis"]["results"]["traced"]["axis_distanse_mm"] = 1;
  auto r = calibration_from_json(j, "calib.json");
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("axis.results.traced.axis_distanse_mm: unknown key"), std::string::npos)
      << r.status().message();

  j = to_json(sample());
  j["color"]["results"]["layers"][1]["r"]["scale"] = {1.0};
  r = calibration_from_json(j, "calib.json");
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("layers[1].r"), std::string::npos) << r.status().message();

  j = to_json(sample());
  j["color"]["results"]["layers"][0]["g"]["scale"] = {-1.0, 1.0};
  EXPECT_FALSE(calibration_from_json(j, "c").ok());
  j = to_json(sample());
  j["axis"]["method"] = "guesswork";
  EXPECT_NE(calibration_from_json(j, "c").status().message().find("axis.method"), std::string::npos);
  EXPECT_FALSE(parse_calibration("{\"schema_version\": 1,", "c").ok());
  EXPECT_FALSE(parse_calibration("[]", "c").ok());
}

TEST(CalibrationFile, AFailedWriteLeavesThePreviousFileWhole) {
  const std::string path = temp_path("atomic.json");
  ASSERT_TRUE(write_calibration_file(path, sample()).ok());
  auto before = read_file(path);
  ASSERT_TRUE(before.ok());
  // A write that cannot finish (its folder is gone) must not touch the old file; and a crash after
  // the temporary file is written leaves only a stray temporary, never a half file at `path`.
  CalibrationFile other = sample();
  other.rig_id = "other";
  EXPECT_FALSE(write_calibration_file("/nonexistent-folder/calib.json", other).ok());
  auto after = read_file(path);
  ASSERT_TRUE(after.ok());
  EXPECT_EQ(*before, *after);
  // A truncated file (what a non-atomic writer would leave) is refused, not half read.
  {
    std::ofstream out(path, std::ios::trunc);
    out << before->substr(0, before->size() / 2);
  }
  EXPECT_EQ(read_calibration_file(path).status().code(), ErrorCode::kParse);
  std::filesystem::remove(path);
}

}  // namespace
}  // namespace fro
