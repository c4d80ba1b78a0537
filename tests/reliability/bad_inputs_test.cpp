// The catalogue of bad inputs of issue 11 (docs/RELIABILITY.md, "Catalogue of bad inputs"): each
// input goes through the public API a user's file or config reaches (solver/scene.h,
// core/calibration_file.h, rig/config.h + rig/rig.h, optics/), and each test asserts the error
// code and that the message names the problem.
#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <fstream>
#include <limits>
#include <string>
#include <vector>

#include <unistd.h>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "core/calibration_file.h"
#include "core/json_fields.h"
#include "core/status.h"
#include "optics/pupil_swim.h"
#include "rig/config.h"
#include "rig/rig.h"
#include "solver/scene.h"

namespace fro {
namespace {

namespace fs = std::filesystem;

bool contains(const std::string& text, const std::string& part) { return text.find(part) != std::string::npos; }

// A folder of its own per test, removed afterwards.
class BadInputs : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = fs::temp_directory_path() / ("fro-reliability-" + std::string(info->name()) + "-" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  std::string path(const std::string& name) const { return (dir_ / name).string(); }
  std::string write(const std::string& name, const std::string& bytes) const {
    std::ofstream(path(name), std::ios::binary) << bytes;
    return path(name);
  }
  std::string write_scene(const std::string& name, const nlohmann::json& scene) const { return write(name, scene.dump()); }

  fs::path dir_;
};

std::string encode_png(const cv::Mat& image) {
  std::vector<uchar> buffer;
  EXPECT_TRUE(cv::imencode(".png", image, buffer));
  return std::string(buffer.begin(), buffer.end());
}

cv::Mat gradient_image(int width, int height) {
  cv::Mat image(height, width, CV_8UC3);
  for (int r = 0; r < height; ++r)
    for (int c = 0; c < width; ++c) image.at<cv::Vec3b>(r, c) = cv::Vec3b(c * 4 % 256, r * 8 % 256, (r + c) % 256);
  return image;
}

// PNG chunks carry a CRC-32 (ISO 3309) over type and data.
std::uint32_t png_crc(const std::string& bytes) {
  std::uint32_t crc = 0xffffffffu;
  for (unsigned char byte : bytes) {
    crc ^= byte;
    for (int bit = 0; bit < 8; ++bit) crc = (crc >> 1) ^ (0xedb88320u & (0u - (crc & 1u)));
  }
  return crc ^ 0xffffffffu;
}

std::string be32(std::uint32_t v) {
  return {static_cast<char>(v >> 24), static_cast<char>(v >> 16), static_cast<char>(v >> 8), static_cast<char>(v)};
}

std::string png_chunk(const std::string& type, const std::string& data) {
  return be32(static_cast<std::uint32_t>(data.size())) + type + data + be32(png_crc(type + data));
}

// A well-formed PNG header declaring width x height (8-bit RGB) with a valid IHDR CRC, then IEND:
// no pixel data at all, so a loader that tried to decode it could only fail as "truncated".
std::string png_header_only(std::uint32_t width, std::uint32_t height) {
  const std::string signature = "\x89PNG\r\n\x1a\n";
  const std::string ihdr = be32(width) + be32(height) + std::string{8, 2, 0, 0, 0};
  return signature + png_chunk("IHDR", ihdr) + png_chunk("IEND", "");
}

// --- truncated PNGs ---------------------------------------------------------------------------

TEST_F(BadInputs, TruncatedPngsAreParseErrorsAtEveryCut) {
  const std::string png = encode_png(gradient_image(64, 32));
  ASSERT_TRUE(solver::decode_png_linear(png, "whole.png").ok());
  // Every cut that loses pixel data: inside the signature, inside IHDR, after IHDR, inside IDAT.
  // (The last 12 bytes are the IEND chunk; a file cut there still holds every pixel.)
  int cuts = 0;
  for (size_t cut = 0; cut + 12 < png.size(); cut += (cut < 40 ? 1 : 7), ++cuts) {
    Result<solver::LinearImage> image = solver::decode_png_linear(png.substr(0, cut), "cut.png");
    ASSERT_FALSE(image.ok()) << "cut at " << cut << " of " << png.size() << " bytes decoded";
    EXPECT_EQ(image.status().code(), ErrorCode::kParse) << cut << ": " << image.status().to_string();
    EXPECT_TRUE(contains(image.status().message(), "cut.png")) << image.status().message();
    EXPECT_TRUE(contains(image.status().message(), "truncated")) << image.status().message();
  }
  EXPECT_GT(cuts, 40);

  // Through a scene file, the message names the file and the field.
  write("half.png", png.substr(0, png.size() / 2));
  Result<solver::Scene> scene = solver::load_scene(write_scene("s.json", {{"planes", {{{"image", "half.png"}, {"depth_d", 1.0}}}}}));
  ASSERT_FALSE(scene.ok());
  EXPECT_EQ(scene.status().code(), ErrorCode::kParse);
  EXPECT_TRUE(contains(scene.status().message(), "s.json: planes[0].image")) << scene.status().message();
  EXPECT_TRUE(contains(scene.status().message(), "half.png: PNG chunk 'IDAT' at byte")) << scene.status().message();
  EXPECT_TRUE(contains(scene.status().message(), "past the end of the file")) << scene.status().message();
}

// Found by fuzz_scene (CI, 19 Dec 2026): a 270-byte PNG whose text chunk after the image declared
// 1 828 716 581 bytes made libpng allocate 1.8 GB before it found the file too short. The chunk walk
// refuses it before libpng sees it; the same file with the chunk's true length decodes.
TEST_F(BadInputs, APngChunkClaimingMoreBytesThanTheFileHoldsIsRefusedBeforeDecoding) {
  const std::string png = encode_png(gradient_image(8, 4));
  const std::string iend = png_chunk("IEND", "");
  ASSERT_EQ(png.substr(png.size() - iend.size()), iend);
  const std::string image = png.substr(0, png.size() - iend.size());
  const std::string text = png_chunk("tEXt", std::string("date:modify\0", 12) + "2026-12-13");
  ASSERT_TRUE(solver::decode_png_linear(image + text + iend, "honest.png").ok());

  std::string lying = text;
  lying.replace(0, 4, be32(1828716581u));
  Result<solver::LinearImage> decoded = solver::decode_png_linear(image + lying + iend, "lying.png");
  ASSERT_FALSE(decoded.ok());
  EXPECT_EQ(decoded.status().code(), ErrorCode::kParse) << decoded.status().to_string();
  EXPECT_TRUE(contains(decoded.status().message(), "lying.png: PNG chunk 'tEXt' at byte " + std::to_string(image.size()) +
                                                       " declares 1828716581 bytes, past the end of the file"))
      << decoded.status().message();

  // A chunk type that is not four letters, an IHDR that is not first, and a file that stops
  // between chunks are refused by the same walk.
  std::string bad_type = image + text + iend;
  bad_type[image.size() + 4] = '\x01';
  EXPECT_TRUE(contains(solver::decode_png_linear(bad_type, "t.png").status().message(), "has no valid type")) << solver::decode_png_linear(bad_type, "t.png").status().message();
  std::string no_ihdr = png;
  no_ihdr.replace(12, 4, "IHDX");
  EXPECT_TRUE(contains(solver::decode_png_linear(no_ihdr, "h.png").status().message(), "first chunk must be a 13-byte IHDR"));
  EXPECT_TRUE(contains(solver::decode_png_linear(image, "e.png").status().message(), "without an IEND chunk (truncated)"));
}

// --- depth maps with impossible values --------------------------------------------------------

TEST_F(BadInputs, DepthMapsWithImpossibleValuesAreRefusedNamingThePixel) {
  const cv::Mat colour(8, 16, CV_32FC3, cv::Scalar(0.5, 0.5, 0.5));
  const float nan = std::numeric_limits<float>::quiet_NaN(), inf = std::numeric_limits<float>::infinity();
  for (float impossible : {nan, -1.0f, inf, -inf}) {
    cv::Mat depth(8, 16, CV_32FC1, cv::Scalar(1.0));
    depth.at<float>(2, 3) = impossible;  // row 2, column 3
    Result<solver::Scene> scene = solver::Scene::from_rgbd(colour, depth, std::nullopt);
    ASSERT_FALSE(scene.ok()) << impossible;
    EXPECT_EQ(scene.status().code(), ErrorCode::kInvalidArgument);
    EXPECT_TRUE(contains(scene.status().message(), "rgbd: depth at (3, 2) must be finite and >= 0 diopters")) << scene.status().message();
  }
  // A plane at a negative or NaN depth, built in code.
  solver::Scene plane = solver::Scene::single_plane(colour, -2.0);
  EXPECT_EQ(solver::validate(plane).code(), ErrorCode::kInvalidArgument);
  EXPECT_TRUE(contains(solver::validate(plane).message(), "planes[0].depth_d: must be finite and >= 0 diopters, got -2")) << solver::validate(plane).message();

  // In files a 16-bit depth PNG cannot hold a negative value; what can be impossible is the scale
  // (negative or zero diopters per unit), an 8-bit or colour depth map, and a size mismatch.
  write("c.png", encode_png(gradient_image(16, 8)));
  write("d.png", encode_png(cv::Mat(8, 16, CV_16UC1, cv::Scalar(1000))));
  write("d8.png", encode_png(cv::Mat(8, 16, CV_8UC1, cv::Scalar(100))));
  write("dsmall.png", encode_png(cv::Mat(4, 8, CV_16UC1, cv::Scalar(1000))));
  auto rgbd = [&](const std::string& depth, double scale) {
    return solver::load_scene(write_scene("r.json", {{"rgbd", {{"color", "c.png"}, {"depth", depth}, {"depth_scale_d", scale}}}}));
  };
  ASSERT_TRUE(rgbd("d.png", 0.001).ok()) << rgbd("d.png", 0.001).status().to_string();
  for (double bad_scale : {-0.001, 0.0}) {
    Result<solver::Scene> r = rgbd("d.png", bad_scale);
    ASSERT_FALSE(r.ok()) << bad_scale;
    EXPECT_EQ(r.status().code(), ErrorCode::kParse);
    EXPECT_TRUE(contains(r.status().message(), "rgbd.depth_scale_d")) << r.status().message();
  }
  Result<solver::Scene> eight_bit = rgbd("d8.png", 0.001);
  ASSERT_FALSE(eight_bit.ok());
  EXPECT_EQ(eight_bit.status().code(), ErrorCode::kParse);
  EXPECT_TRUE(contains(eight_bit.status().message(), "rgbd.depth: must be a 16-bit single-channel PNG")) << eight_bit.status().message();
  Result<solver::Scene> small = rgbd("dsmall.png", 0.001);
  ASSERT_FALSE(small.ok());
  EXPECT_EQ(small.status().code(), ErrorCode::kParse);
  EXPECT_TRUE(contains(small.status().message(), "rgbd.depth: size 8x4 does not match the colour image's 16x8")) << small.status().message();
}

// --- images of 0 x 0 and of 100000 x 100000 ---------------------------------------------------

// Found by this suite and fixed: Scene::single_plane of an empty cv::Mat threw cv::Exception out of
// cv::pow instead of returning a scene validate() refuses.
TEST_F(BadInputs, SinglePlaneOfAnEmptyPictureIsAnErrorNotAnException) {
  solver::Scene scene;
  ASSERT_NO_THROW(scene = solver::Scene::single_plane(cv::Mat(), 1.0));
  EXPECT_EQ(solver::validate(scene).code(), ErrorCode::kInvalidArgument);
}

TEST_F(BadInputs, ZeroByZeroImagesAreRefused) {
  Result<solver::LinearImage> header = solver::decode_png_linear(png_header_only(0, 0), "empty.png");
  ASSERT_FALSE(header.ok());
  EXPECT_EQ(header.status().code(), ErrorCode::kParse);
  EXPECT_TRUE(contains(header.status().message(), "empty.png: PNG declares an empty image")) << header.status().message();
  // One side zero is empty too.
  EXPECT_EQ(solver::decode_png_linear(png_header_only(640, 0), "flat.png").status().code(), ErrorCode::kParse);

  // In code: an empty RGB-D pair, and a scene whose plane holds no picture.
  solver::Scene scene = solver::Scene::single_plane(cv::Mat(1, 1, CV_32FC3, cv::Scalar(0.5, 0.5, 0.5)), 1.0);
  scene.planes[0].color = cv::Mat();
  EXPECT_EQ(solver::validate(scene).code(), ErrorCode::kInvalidArgument);
  EXPECT_TRUE(contains(solver::validate(scene).message(), "planes[0]: image is empty")) << solver::validate(scene).message();
  Result<solver::Scene> rgbd = solver::Scene::from_rgbd(cv::Mat(), cv::Mat(), std::nullopt);
  EXPECT_EQ(rgbd.status().code(), ErrorCode::kInvalidArgument);
  EXPECT_TRUE(contains(rgbd.status().message(), "rgbd: colour image is empty")) << rgbd.status().message();
}

TEST_F(BadInputs, A100000By100000PngIsRefusedFromItsHeaderBeforeDecoding) {
  // The header alone: a loader that allocated and decoded would fail as truncated (kParse), or
  // ask for 100000 x 100000 x 3 floats (112 GiB). Refused by size, it says resource_exhausted.
  const std::string huge = png_header_only(100000, 100000);
  ASSERT_LT(huge.size(), 64u);
  Result<solver::LinearImage> image = solver::decode_png_linear(huge, "huge.png");
  ASSERT_FALSE(image.ok());
  EXPECT_EQ(image.status().code(), ErrorCode::kResourceExhausted) << image.status().to_string();
  EXPECT_TRUE(contains(image.status().message(), "huge.png: PNG declares 100000x100000 pixels, over the limit")) << image.status().message();

  // The contrast that shows it is the header check: the same header-only file at a small size
  // gets past the size check and fails in the decoder.
  Result<solver::LinearImage> small = solver::decode_png_linear(png_header_only(64, 32), "small.png");
  ASSERT_FALSE(small.ok());
  EXPECT_EQ(small.status().code(), ErrorCode::kParse) << small.status().to_string();

  // One huge side is enough; and through a scene file the field is named.
  EXPECT_EQ(solver::decode_png_linear(png_header_only(100000, 1), "wide.png").status().code(), ErrorCode::kResourceExhausted);
  write("huge.png", huge);
  Result<solver::Scene> scene = solver::load_scene(write_scene("s.json", {{"planes", {{{"image", "huge.png"}, {"depth_d", 1.0}}}}}));
  ASSERT_FALSE(scene.ok());
  EXPECT_EQ(scene.status().code(), ErrorCode::kResourceExhausted);
  EXPECT_TRUE(contains(scene.status().message(), "s.json: planes[0].image")) << scene.status().message();
  // As an RGB-D depth map, too.
  write("c.png", encode_png(gradient_image(16, 8)));
  Result<solver::Scene> rgbd = solver::load_scene(
      write_scene("r.json", {{"rgbd", {{"color", "c.png"}, {"depth", "huge.png"}, {"depth_scale_d", 0.001}}}}));
  ASSERT_FALSE(rgbd.ok());
  EXPECT_EQ(rgbd.status().code(), ErrorCode::kResourceExhausted);
  EXPECT_TRUE(contains(rgbd.status().message(), "r.json: rgbd.depth")) << rgbd.status().message();
}

// --- gaze angles beyond the model's domain ----------------------------------------------------

TEST_F(BadInputs, GazeAnglesBeyondTheModelsDomainAreOutOfRange) {
  for (double theta : {90.0, 95.0, -120.0, 1e9}) {
    for (bool traced : {false, true}) {
      optics::PupilSwimInput in{1.0, 0.4, 0.0125, {theta, 0}};
      Result<optics::PupilSwim> swim = traced ? optics::pupil_swim_traced(in) : optics::pupil_swim_closed_form(in);
      ASSERT_FALSE(swim.ok()) << theta;
      EXPECT_EQ(swim.status().code(), ErrorCode::kOutOfRange) << swim.status().to_string();
      EXPECT_TRUE(contains(swim.status().message(), "theta_x_deg")) << swim.status().message();
      EXPECT_TRUE(contains(swim.status().message(), "90 deg")) << swim.status().message();
    }
  }
  // The vertical angle too.
  Result<optics::PupilSwim> vertical = optics::pupil_swim_traced({1.0, 0.4, 0.0125, {0, 91}});
  EXPECT_EQ(vertical.status().code(), ErrorCode::kOutOfRange);
  EXPECT_TRUE(contains(vertical.status().message(), "theta_y_deg")) << vertical.status().message();

  // A rig config asking the solver or the stream for such gazes is refused at parse, naming the field.
  for (const char* section : {"solver", "stream"}) {
    nlohmann::json config = nlohmann::json::parse(rig::default_config_text());
    config[section]["gazes_deg"] = {0, 95};
    Result<rig::RigConfig> parsed = rig::parse_rig_config(config, "rig.json", dir_.string());
    ASSERT_FALSE(parsed.ok()) << section;
    EXPECT_EQ(parsed.status().code(), ErrorCode::kParse);
    EXPECT_TRUE(contains(parsed.status().message(), std::string(section) + ".gazes_deg")) << parsed.status().message();
    EXPECT_TRUE(contains(parsed.status().message(), "95")) << parsed.status().message();
  }
}

// --- calibration files from a newer schema ----------------------------------------------------

TEST_F(BadInputs, ACalibrationFileFromANewerSchemaIsRefusedNamingTheVersion) {
  CalibrationFile file;
  file.rig_id = "sim-system2";
  const std::string written = path("calib.json");
  ASSERT_TRUE(write_calibration_file(written, file).ok());
  ASSERT_TRUE(read_calibration_file(written).ok()) << read_calibration_file(written).status().to_string();

  nlohmann::json newer = to_json(file);
  newer["schema_version"] = kCalibrationSchemaVersion + 1;
  newer["a_field_of_version_2"] = {{"x", 1}};  // what a newer fro might add: not even looked at
  write("newer.json", newer.dump());
  Result<CalibrationFile> read = read_calibration_file(path("newer.json"));
  ASSERT_FALSE(read.ok());
  EXPECT_EQ(read.status().code(), ErrorCode::kUnsupported) << read.status().to_string();
  EXPECT_TRUE(contains(read.status().message(), "schema_version 2 is newer than this fro reads (1)")) << read.status().message();
  EXPECT_TRUE(contains(read.status().message(), "newer.json")) << read.status().message();

  // A rig config from a newer schema, likewise.
  nlohmann::json config = nlohmann::json::parse(rig::default_config_text());
  config["schema"] = rig::kRigConfigSchema + 1;
  Result<rig::RigConfig> parsed = rig::parse_rig_config(config, "rig.json", dir_.string());
  ASSERT_FALSE(parsed.ok());
  EXPECT_TRUE(contains(parsed.status().message(), "schema")) << parsed.status().message();
}

// --- configs that name absent devices ---------------------------------------------------------

rig::RigConfig sim_config() {
  rig::RigConfig c = rig::default_config();
  c.stage.home_on_open = false;
  return c;
}

TEST_F(BadInputs, ConfigsThatNameAbsentDevicesAreNotFoundNamingTheDevice) {
  struct Case {
    const char* what;
    std::function<void(rig::RigConfig&)> edit;
    std::vector<std::string> named;  // parts the message must hold
  };
  const std::vector<Case> cases = {
      {"v4l2 camera", [](rig::RigConfig& c) { c.camera.uri = "v4l2:/dev/video-fro-absent"; }, {"/dev/video-fro-absent", "no such device"}},
      {"sim panel 5", [](rig::RigConfig& c) { c.layers[1].panel = "sim:5"; }, {"sim panel 5", "has 2 panels"}},
      {"X display :917", [](rig::RigConfig& c) { c.layers[0].panel = "x11::917@0,0,700x350"; }, {"':917'", "cannot be opened"}},
      {"USB stage 1209:00ff", [](rig::RigConfig& c) { c.stage.uri = "usb:1209:00ff"; }, {"1209:00ff"}},
      {"camera scheme", [](rig::RigConfig& c) { c.camera.uri = "gopher:cam"; }, {"gopher", "no backend"}},
  };
  for (const Case& k : cases) {
    rig::RigConfig config = sim_config();
    k.edit(config);
    Result<std::unique_ptr<rig::Rig>> opened = rig::Rig::open(config);
    ASSERT_FALSE(opened.ok()) << k.what;
    EXPECT_EQ(opened.status().code(), ErrorCode::kNotFound) << k.what << ": " << opened.status().to_string();
    for (const std::string& part : k.named)
      EXPECT_TRUE(contains(opened.status().message(), part)) << k.what << ": " << opened.status().message();
  }
}

// --- a scene that names itself ----------------------------------------------------------------

TEST_F(BadInputs, ASceneThatNamesItselfIsNotAPicture) {
  // Scenes cannot include scenes, so a scene naming itself cannot recurse: its own JSON is read as
  // the picture and refused as not a PNG, naming the field.
  const std::string self = write_scene("self.json", {{"planes", {{{"image", "self.json"}, {"depth_d", 1.0}}}}});
  Result<solver::Scene> scene = solver::load_scene(self);
  ASSERT_FALSE(scene.ok());
  EXPECT_EQ(scene.status().code(), ErrorCode::kParse) << scene.status().to_string();
  EXPECT_TRUE(contains(scene.status().message(), "self.json: planes[0].image")) << scene.status().message();
  EXPECT_TRUE(contains(scene.status().message(), "not a PNG file")) << scene.status().message();

  // The RGB-D form naming itself as colour or as depth.
  for (const char* field : {"color", "depth"}) {
    write("c.png", encode_png(gradient_image(16, 8)));
    write("d.png", encode_png(cv::Mat(8, 16, CV_16UC1, cv::Scalar(1000))));
    nlohmann::json rgbd = {{"color", "c.png"}, {"depth", "d.png"}, {"depth_scale_d", 0.001}};
    rgbd[field] = "self_rgbd.json";
    Result<solver::Scene> r = solver::load_scene(write_scene("self_rgbd.json", {{"rgbd", rgbd}}));
    ASSERT_FALSE(r.ok()) << field;
    EXPECT_EQ(r.status().code(), ErrorCode::kParse) << r.status().to_string();
    EXPECT_TRUE(contains(r.status().message(), std::string("self_rgbd.json: rgbd.") + field)) << r.status().message();
    EXPECT_TRUE(contains(r.status().message(), "not a PNG file")) << r.status().message();
  }
}

// --- numbers beyond a double (found by tests/reliability/mutate, fixed) ------------------------

// nlohmann::json::parse throws json::out_of_range (406, "number overflow") for a number beyond a
// double, such as 1e309; parse_json caught only json::parse_error, so a control request
// `{"cmd":"status","id":1e309}` aborted frod, and a rig config or calibration file holding such a
// number aborted it at start-up. parse_json now turns every json::exception into a ParseError.
TEST_F(BadInputs, ANumberBeyondADoubleIsAParseErrorNotAnException) {
  Result<nlohmann::json> json = Result<nlohmann::json>(InternalError("not parsed"));
  ASSERT_NO_THROW(json = parse_json(R"({"depth_d": 1e309})", "big.json"));
  EXPECT_EQ(json.status().code(), ErrorCode::kParse);
  EXPECT_TRUE(contains(json.status().message(), "big.json")) << json.status().message();

  Result<CalibrationFile> calibration = Result<CalibrationFile>(InternalError("not parsed"));
  ASSERT_NO_THROW(calibration = parse_calibration(R"({"schema_version": 1e309})", "calib.json"));
  EXPECT_EQ(calibration.status().code(), ErrorCode::kParse);

  nlohmann::json with_marker = nlohmann::json::parse(rig::default_config_text());
  with_marker["sim_stage_speedup"] = "OVERFLOW";
  std::string config = with_marker.dump();
  config.replace(config.find("\"OVERFLOW\""), 10, "-1e309");
  write("rig.json", config);
  Result<rig::RigConfig> parsed = Result<rig::RigConfig>(InternalError("not parsed"));
  ASSERT_NO_THROW(parsed = rig::load_rig_config(path("rig.json")));
  EXPECT_EQ(parsed.status().code(), ErrorCode::kParse);
}

}  // namespace
}  // namespace fro
