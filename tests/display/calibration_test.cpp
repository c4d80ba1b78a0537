#include "display/calibration.h"

#include <unistd.h>

#include <filesystem>

#include <gtest/gtest.h>

namespace fro::display {
namespace {

std::string temp_path(const std::string& name) {
  return (std::filesystem::temp_directory_path() / ("fro-display-" + std::to_string(::getpid()) + "-" + name)).string();
}

CalibrationFile file_with_alignment() {
  CalibrationFile f;
  f.rig_id = "test";
  ColorCalibration c;
  c.dots_x = 9;
  c.dots_y = 5;
  c.time_utc = "2026-12-13T16:00:00Z";
  c.layers.resize(2);
  c.layers[1].channels[0].scale = {1.002, 1.001};    // r
  c.layers[1].channels[0].offset_px = {0.3, -0.4};
  c.layers[0].channels[2].scale = {0.998, 0.999};    // b
  c.layers[0].channels[2].offset_px = {-1.5, 0.25};
  f.color = c;
  return f;
}

TEST(Calibration, ReadsTheCorrectionsOfEveryLayerAndChannel) {
  const std::string path = temp_path("cal.json");
  ASSERT_TRUE(write_calibration_file(path, file_with_alignment()).ok());
  Result<ColorAlignment> a = read_alignment(path, 2);
  std::filesystem::remove(path);
  ASSERT_TRUE(a.ok()) << a.status().to_string();
  EXPECT_EQ(a->layers[1][Channel::kR].scale, cv::Point2d(1.002, 1.001));
  EXPECT_EQ(a->layers[1][Channel::kR].offset, cv::Point2d(0.3, -0.4));
  EXPECT_EQ(a->layers[0][Channel::kB].scale, cv::Point2d(0.998, 0.999));
  EXPECT_EQ(a->layers[0][Channel::kB].offset, cv::Point2d(-1.5, 0.25));
  EXPECT_TRUE(a->layers[0][Channel::kG].is_identity());
}

TEST(Calibration, RefusesAMissingSectionAWrongLayerCountAndAMissingFile) {
  CalibrationFile none;
  EXPECT_EQ(alignment_from_calibration(none, 2, "cal.json").status().code(), ErrorCode::kFailedPrecondition);
  Result<ColorAlignment> wrong = alignment_from_calibration(file_with_alignment(), 3, "cal.json");
  ASSERT_FALSE(wrong.ok());
  EXPECT_NE(wrong.status().message().find("2 layers"), std::string::npos) << wrong.status().message();
  CalibrationFile wild = file_with_alignment();
  wild.color->layers[0].channels[1].scale = {5.0, 1.0};
  Result<ColorAlignment> bad = alignment_from_calibration(wild, 2, "cal.json");
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("layers[0].g.scale"), std::string::npos) << bad.status().message();
  EXPECT_EQ(read_alignment(temp_path("absent.json"), 2).status().code(), ErrorCode::kNotFound);
}

}  // namespace
}  // namespace fro::display
