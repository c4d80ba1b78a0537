#include "sim/rig.h"

#include <gtest/gtest.h>

#include <cmath>
#include <thread>

#include <opencv2/imgproc.hpp>

#include "display/alignment.h"
#include "display/gamma.h"
#include "optics/viewer.h"
#include "tests/sim/sim_test_util.h"

namespace fro::sim {
namespace {

using testing::centroid;
using testing::make_rig;
using testing::show;
using testing::small_options;

cv::Mat uniform(cv::Size size, int b, int g, int r) { return cv::Mat(size, CV_8UC3, cv::Scalar(b, g, r)); }

cv::Mat random_texture(cv::Size size, uint64_t seed) {
  cv::Mat img(size, CV_8UC3);
  cv::RNG rng(seed);
  rng.fill(img, cv::RNG::UNIFORM, 0, 256);
  // Low-pass a little so the texture holds frequencies up to a few panel pixels.
  cv::GaussianBlur(img, img, cv::Size(0, 0), 1.0);
  return img;
}

cv::Size layer_size(const SimRig& rig, int j) {
  const auto& s = rig.options().layers.layers[j].sampling;
  return {s.width, s.height};
}

double psnr_relative(const cv::Mat& a, const cv::Mat& b) {
  double peak;
  cv::minMaxLoc(a.reshape(1), nullptr, &peak);
  const double mse = cv::norm(a, b, cv::NORM_L2SQR) / static_cast<double>(a.total() * a.channels());
  return 10.0 * std::log10(peak * peak / std::max(mse, 1e-30));
}

Result<capture::Frame> grab_one(SimRig& rig, const capture::CameraSettings& settings) {
  auto cam = rig.camera();
  FRO_RETURN_IF_ERROR(cam->configure(settings));
  FRO_RETURN_IF_ERROR(cam->start());
  auto frame = cam->grab(std::chrono::milliseconds(1000));
  FRO_RETURN_IF_ERROR(cam->stop());
  return frame;
}

// ------------------------------------------------------------------------------------------------

TEST(SimTruthTest, DeterministicFromTheSeed) {
  const SimOptions o = small_options(true, true, 42);
  const SimTruth a = SimTruth::from_seed(42, o), b = SimTruth::from_seed(42, o), c = SimTruth::from_seed(43, o);
  EXPECT_EQ(a.to_json(), b.to_json());
  EXPECT_NE(a.to_json(), c.to_json());
  // Imperfections on: every kind of imperfection is present.
  ASSERT_EQ(a.layers.size(), 2u);
  for (const LayerTruth& L : a.layers) {
    EXPECT_NE(L.depth_error_d, 0.0);
    EXPECT_NE(L.rotation_deg, 0.0);
    EXPECT_GT(L.channel[static_cast<int>(display::Channel::kR)].magnification_x, 1.0);
    EXPECT_LT(L.channel[static_cast<int>(display::Channel::kB)].magnification_x, 1.0);
    EXPECT_EQ(L.channel[static_cast<int>(display::Channel::kG)].magnification_x, 1.0);
    EXPECT_GT(L.black_level_nits, 0.0);
  }
  EXPECT_NE(a.camera.axis_distance_m, 0.035);
  EXPECT_NEAR(a.camera.axis_distance_m, 0.035, 0.0031);
  EXPECT_NE(a.camera.stage_angle_offset_deg, 0.0);
  EXPECT_GT(a.camera.read_noise_e, 0.0);
}

TEST(SimTruthTest, SwitchesGiveTheNominalRig) {
  SimOptions o = small_options(false, false, 42);
  const SimTruth t = SimTruth::from_seed(42, o);
  for (const LayerTruth& L : t.layers) {
    EXPECT_EQ(L.depth_error_d, 0.0);
    EXPECT_EQ(L.rotation_deg, 0.0);
    for (const ChannelImaging& c : L.channel) {
      EXPECT_EQ(c.magnification_x, 1.0);
      EXPECT_EQ(c.offset_y_px, 0.0);
    }
  }
  EXPECT_EQ(t.camera.axis_distance_m, 0.035);
  EXPECT_EQ(t.camera.stage_angle_offset_deg, 0.0);
  EXPECT_EQ(t.camera.read_noise_e, 0.0);
  EXPECT_FALSE(t.camera.photon_noise);
  o.eye = true;
  EXPECT_EQ(SimTruth::from_seed(42, o).camera.axis_distance_m, 0.0125);
  o.imperfections = true;
  EXPECT_NEAR(SimTruth::from_seed(42, o).camera.axis_distance_m, 0.0125, 0.00101);
  // Noise on, imperfections off: the noise switch does not move the optics.
  SimOptions n = small_options(false, true, 42);
  EXPECT_EQ(SimTruth::from_seed(42, n).layers[0].depth_error_d, 0.0);
}

TEST(SimTruthTest, FramesAreDeterministicPerSeedAndFrameId) {
  const SimOptions o = small_options(true, true, 5);
  auto a = make_rig(o), b = make_rig(o);
  const cv::Mat tex = random_texture(layer_size(*a, 0), 3);
  show(*a, 0, tex);
  show(*b, 0, tex);
  auto ca = a->camera(), cb = b->camera();
  ASSERT_TRUE(ca->start().ok());
  ASSERT_TRUE(cb->start().ok());
  auto fa1 = ca->grab(std::chrono::milliseconds(100)), fb1 = cb->grab(std::chrono::milliseconds(100));
  auto fa2 = ca->grab(std::chrono::milliseconds(100));
  ASSERT_TRUE(fa1.ok() && fb1.ok() && fa2.ok());
  EXPECT_EQ(fa1->frame_id, 1u);
  EXPECT_EQ(fa2->frame_id, 2u);
  EXPECT_EQ(cv::norm(fa1->image, fb1->image, cv::NORM_INF), 0.0);  // same seed, same frame id
  EXPECT_GT(cv::norm(fa1->image, fa2->image, cv::NORM_INF), 0.0);  // the noise differs per frame
  EXPECT_GT(fa2->timestamp_ns, fa1->timestamp_ns);
  EXPECT_NEAR(static_cast<double>(fa2->timestamp_ns - fa1->timestamp_ns), 1e9 / o.frame_rate_hz, 1.0);
}

TEST(SimTruthTest, TheInterfacesCarryNoTruth) {
  // What code under test gets: a registry of backends. The camera reports what was negotiated and
  // the nominal lens; the truth (here an axis 1-3 mm off and a stage offset) is not reachable
  // through capture::Camera or display::Panel, only through SimRig::truth().
  auto rig = make_rig(small_options(true, true, 11));
  capture::CameraRegistry cameras;
  display::PanelRegistry panels;
  add_backends(rig, cameras, panels);
  auto cam = cameras.open("sim:");
  ASSERT_TRUE(cam.ok()) << cam.status().to_string();
  const capture::CameraInfo info = (*cam)->info();
  EXPECT_EQ(info.width, 256);
  EXPECT_EQ(info.model.find("axis"), std::string::npos);
  EXPECT_TRUE(panels.open("sim:0").ok());
  EXPECT_TRUE(panels.open("sim:1").ok());
  EXPECT_FALSE(panels.open("sim:2").ok());
  EXPECT_FALSE(panels.open("sim:x").ok());
  EXPECT_FALSE(cameras.open("sim:other").ok());
  EXPECT_NE(rig->truth().camera.axis_distance_m, rig->options().nominal_camera().axis_distance_m);
}

// ------------------------------------------------------------------------------------------------

TEST(SimPhotometryTest, BlackLevelMaxLuminanceAndTransferFunction) {
  auto rig = make_rig(small_options(false, false));
  const LayerTruth& L0 = rig->truth().layers[0];
  const LayerTruth& L1 = rig->truth().layers[1];
  const cv::Rect centre(90, 50, 12, 8);
  for (int code : {0, 64, 128, 200, 255}) {
    show(*rig, 0, uniform(layer_size(*rig, 0), code, code, code));
    auto lum = rig->render_luminance({0.0, 1.0}, centre);
    ASSERT_TRUE(lum.ok()) << lum.status().to_string();
    // Layer 1 shows black and still emits its black level; the layers add.
    const double expected = L0.black_level_nits + L0.max_luminance_nits * display::decode_8bit(code, L0.transfer) +
                            L1.black_level_nits;
    const cv::Scalar mean = cv::mean(*lum);
    for (int p = 0; p < 3; ++p) EXPECT_NEAR(mean[p], expected, 1e-3 * expected + 1e-4) << "code " << code;
  }
  // sRGB: code 128 decodes to 0.2158 of the maximum, not 0.5.
  EXPECT_NEAR(display::decode_8bit(128, L0.transfer), 0.2158, 1e-3);
  // Brightness (the firmware's command) scales the emission but not the black level.
  show(*rig, 0, uniform(layer_size(*rig, 0), 255, 255, 255));
  ASSERT_TRUE(rig->set_panel_brightness(0, 0.5).ok());
  auto half = rig->render_luminance({0.0, 1.0}, centre);
  ASSERT_TRUE(half.ok());
  EXPECT_NEAR(cv::mean(*half)[1], L0.black_level_nits + 0.5 * L0.max_luminance_nits + L1.black_level_nits, 1e-3);
}

TEST(SimPhotometryTest, DigitalNumbersFollowExposureAndGain) {
  auto rig = make_rig(small_options(false, false));
  show(*rig, 0, uniform(layer_size(*rig, 0), 180, 180, 180));
  const double nits = cv::mean(*rig->render_luminance({0.0, 1.0}, cv::Rect(90, 50, 8, 8)))[0];
  const CameraTruth& ct = rig->truth().camera;
  capture::CameraSettings s;
  s.exposure_us = 5000;
  s.gain_db = 6.0;
  s.pixel_format = capture::PixelFormat::kMono16;
  s.region = cv::Rect(90, 50, 8, 8);
  auto frame = grab_one(*rig, s);
  ASSERT_TRUE(frame.ok()) << frame.status().to_string();
  ASSERT_EQ(frame->image.type(), CV_16UC1);
  const double expected = nits * 5000e-6 * ct.electrons_per_nit_s * std::pow(10.0, 6.0 / 20.0) * 4095.0 / ct.full_well_e;
  EXPECT_NEAR(cv::mean(frame->image)[0], expected, 0.6);
  // Saturation: a long exposure clips at the 12-bit maximum.
  s.exposure_us = 200000;
  auto clipped = grab_one(*rig, s);
  ASSERT_TRUE(clipped.ok());
  double mx;
  cv::minMaxLoc(clipped->image, nullptr, &mx);
  EXPECT_EQ(mx, 4095.0);
}

// ------------------------------------------------------------------------------------------------

double sharpness(const cv::Mat& img) {
  cv::Mat f, lap;
  img.convertTo(f, CV_64F);
  cv::Laplacian(f, lap, CV_64F);
  cv::Scalar m, sd;
  cv::meanStdDev(lap, m, sd);
  return sd[0];
}

TEST(SimCameraTest, TheLayerInFocusIsSharper) {
  auto rig = make_rig(small_options(false, false));
  // A fine texture on the front layer (1.0 D), black behind.
  show(*rig, 0, random_texture(layer_size(*rig, 0), 9));
  capture::CameraSettings s;
  s.pixel_format = capture::PixelFormat::kMono16;
  double sharp[3];
  const double focus[3] = {1.0, 0.4, 2.0};
  for (int i = 0; i < 3; ++i) {
    s.focus_d = focus[i];
    auto f = grab_one(*rig, s);
    ASSERT_TRUE(f.ok());
    sharp[i] = sharpness(f->image);
  }
  EXPECT_GT(sharp[0], 1.5 * sharp[1]);
  EXPECT_GT(sharp[0], 1.5 * sharp[2]);
  // And the back layer is sharpest at its own depth.
  show(*rig, 1, random_texture(layer_size(*rig, 1), 9));
  s.focus_d = 0.4;
  const double back_in = sharpness(grab_one(*rig, s)->image);
  s.focus_d = 1.0;
  const double back_out = sharpness(grab_one(*rig, s)->image);
  EXPECT_GT(back_in, 1.5 * back_out);
}

TEST(SimCameraTest, FastRendererMatchesTheRayTrace) {
  for (bool imperfections : {false, true}) {
    SimOptions o = small_options(imperfections, false);
    o.blur_oversampling = 2;  // the default of full-size rigs
    auto rig = make_rig(o);
    show(*rig, 0, random_texture(layer_size(*rig, 0), 1));
    auto p1 = rig->panel(1);
    ASSERT_TRUE((*p1)->show(random_texture(layer_size(*rig, 1), 2)).ok());
    ASSERT_TRUE((*p1)->commit().ok());
    // The centre, where the footprint kernel is exact, and a corner, where it is furthest off.
    for (const cv::Rect region : {cv::Rect(96, 48, 64, 48), cv::Rect(0, 0, 64, 48)}) {
      for (double turn : {0.0, 4.0}) {
        const ViewState view{turn, 0.7};
        auto fast = rig->render_luminance(view, region, RenderMode::kFast);
        auto trace = rig->render_luminance(view, region, RenderMode::kRayTrace);
        ASSERT_TRUE(fast.ok() && trace.ok());
        EXPECT_GT(psnr_relative(*trace, *fast), 40.0)
            << "turn " << turn << " imperfections " << imperfections << " region x " << region.x;
      }
    }
  }
}

// Where the camera, turned by `turn_deg` about an axis r behind its pupil, sees the world point X.
cv::Point2d project(const SimRig& rig, double turn_deg, const optics::Vec3& X) {
  optics::ViewerModel cam = rig.options().nominal_camera();
  cam.axis_distance_m = rig.truth().camera.axis_distance_m;
  const optics::Gaze g{turn_deg, 0};
  const optics::Vec3 q = optics::gaze_rotation(g).transpose() * (X - optics::pupil_centre(cam, g));
  const optics::ImageSampling s = rig.options().sensor_sampling();
  return {s.col_of_u(q.x() / q.z()), s.row_of_v(q.y() / q.z())};
}

TEST(SimCameraTest, StageAngleMovesTheImageAsTheGeometrySays) {
  auto rig = make_rig(small_options(true, false, 3));  // imperfections on: the true axis and offset
  const cv::Size size = layer_size(*rig, 1);
  cv::Mat dot = cv::Mat::zeros(size, CV_8UC3);
  const cv::Point at(size.width / 2 + 20, size.height / 2 - 10);
  // Green only: the mono sensor would see red and blue where the chromatic aberration puts them.
  cv::rectangle(dot, cv::Rect(at.x - 1, at.y - 1, 3, 3), cv::Scalar(0, 255, 0), cv::FILLED);
  show(*rig, 1, dot);  // the back layer (0.4 D nominal)
  capture::CameraSettings s;
  s.pixel_format = capture::PixelFormat::kMono16;
  s.focus_d = rig->truth().true_depth_d(1, rig->options().layers);
  const auto& L = rig->options().layers.layers[1];
  const LayerTruth& T = rig->truth().layers[1];
  // The green channel of the dot's centre appears rotated about the panel centre by the layer's rotation.
  const double kx = (size.width - 1) / 2.0, ky = (size.height - 1) / 2.0, phi = optics::deg_to_rad(T.rotation_deg);
  const double ax = kx + std::cos(phi) * (at.x - kx) + std::sin(phi) * (at.y - ky);
  const double ay = ky - std::sin(phi) * (at.x - kx) + std::cos(phi) * (at.y - ky);
  const double Z = 1.0 / s.focus_d.value();
  const optics::Vec3 X(L.sampling.u_of_col(ax) * Z, L.sampling.v_of_row(ay) * Z, Z);
  cv::Point2d previous(-1, -1);
  for (double stage : {-3.0, 0.0, 4.0}) {
    rig->set_stage_angle_deg(stage);
    auto f = grab_one(*rig, s);
    ASSERT_TRUE(f.ok());
    const cv::Point2d c = centroid(f->image, 20.0);
    const cv::Point2d expected = project(*rig, stage + rig->truth().camera.stage_angle_offset_deg, X);
    EXPECT_NEAR(c.x, expected.x, 0.15) << "stage " << stage;
    EXPECT_NEAR(c.y, expected.y, 0.15) << "stage " << stage;
    if (previous.x >= 0) {
      EXPECT_LT(c.x, previous.x - 10.0);  // turning right moves the image left
    }
    previous = c;
  }
  // The angle source (the firmware's stage) replaces the constant.
  rig->set_stage_angle_source([] { return 5.0; });
  EXPECT_EQ(rig->stage_angle_deg(), 5.0);
}

TEST(SimCameraTest, ChromaticMagnificationAndOffsetAreTheTruth) {
  auto rig = make_rig(small_options(true, false, 8));
  const cv::Size size = layer_size(*rig, 0);
  // A white dot away from the centre, so that magnification shows as well as the offset.
  const cv::Point at(size.width / 2 + 100, size.height / 2 + 50);
  cv::Mat dot = cv::Mat::zeros(size, CV_8UC3);
  cv::rectangle(dot, cv::Rect(at.x - 1, at.y - 1, 3, 3), cv::Scalar(255, 255, 255), cv::FILLED);
  show(*rig, 0, dot);
  const double focus = rig->truth().true_depth_d(0, rig->options().layers);
  // At turn 0 the pupil sits at the origin and tangent maps linearly to tangent.
  auto lum = rig->render_luminance({0.0, focus});
  ASSERT_TRUE(lum.ok());
  std::vector<cv::Mat> planes;
  cv::split(*lum, planes);
  const cv::Point2d green = centroid(planes[1], 5.0);
  const double kx = (size.width - 1) / 2.0, ky = (size.height - 1) / 2.0;
  const auto& ls = rig->options().layers.layers[0].sampling;
  const optics::ImageSampling ss = rig->options().sensor_sampling();
  const double px_ratio_x = (ls.tangent_span_x() / ls.width) / (ss.tangent_span_x() / ss.width);
  const double px_ratio_y = (ls.tangent_span_y() / ls.height) / (ss.tangent_span_y() / ss.height);
  double largest = 0;
  for (display::Channel c : {display::Channel::kR, display::Channel::kB}) {
    const cv::Point2d seen = centroid(planes[display::bgr_index(c)], 5.0);
    const ChannelImaging& m = rig->truth().layers[0].channel[static_cast<int>(c)];
    // Channel c relative to green in panel pixels, then in sensor pixels. The layer's small rotation
    // turns this difference by a few milliradians only.
    const double dx_panel = (m.magnification_x - 1.0) * (at.x - kx) + m.offset_x_px;
    const double dy_panel = (m.magnification_y - 1.0) * (at.y - ky) + m.offset_y_px;
    largest = std::max(largest, std::hypot(dx_panel, dy_panel));
    EXPECT_NEAR(seen.x - green.x, dx_panel * px_ratio_x, 0.05) << display::channel_name(c);
    EXPECT_NEAR(seen.y - green.y, dy_panel * px_ratio_y, 0.05) << display::channel_name(c);
  }
  EXPECT_GT(largest, 0.2);  // the test can see the effect
}

TEST(SimCameraTest, SeeThroughBackgroundAddsAndMirroredPanelsFlip) {
  SimOptions o = small_options(false, false);
  Background bg;
  bg.linear_bgr = cv::Mat(40, 60, CV_32FC3, cv::Scalar(0.5, 0.5, 0.5));
  bg.luminance_nits = 20.0;
  o.background = bg;
  o.mirror_x = {true, false};
  auto rig = make_rig(o);
  const cv::Rect centre(120, 64, 16, 16);
  const double layers_black = rig->truth().layers[0].black_level_nits + rig->truth().layers[1].black_level_nits;
  EXPECT_NEAR(cv::mean(*rig->render_luminance({0.0, 1.0}, centre))[1], layers_black + 10.0, 1e-3);
  // A dot left of centre on the mirrored panel appears right of centre.
  const cv::Size size = layer_size(*rig, 0);
  cv::Mat dot = cv::Mat::zeros(size, CV_8UC3);
  cv::rectangle(dot, cv::Rect(size.width / 2 - 41, size.height / 2 - 1, 3, 3), cv::Scalar(0, 255, 0), cv::FILLED);
  show(*rig, 0, dot);
  auto lum = rig->render_luminance({0.0, 1.0});
  ASSERT_TRUE(lum.ok());
  std::vector<cv::Mat> planes;
  cv::split(*lum, planes);
  const cv::Point2d c = centroid(planes[1], layers_black + 10.0 + 1.0);
  EXPECT_GT(c.x, 128 + 30);
}

// ------------------------------------------------------------------------------------------------

TEST(SimSensorTest, MonoAndBayerFormats) {
  auto mono = make_rig(small_options(false, false));
  show(*mono, 0, uniform(layer_size(*mono, 0), 0, 0, 255));  // pure red
  capture::CameraSettings s;
  auto f8 = grab_one(*mono, s);
  ASSERT_TRUE(f8.ok());
  EXPECT_EQ(f8->image.type(), CV_8UC1);
  EXPECT_EQ(f8->source_format, capture::PixelFormat::kMono8);
  s.pixel_format = capture::PixelFormat::kMono16;
  s.exposure_us = 1e6;
  auto f16 = grab_one(*mono, s);
  ASSERT_TRUE(f16.ok());
  double mx;
  cv::minMaxLoc(f16->image, nullptr, &mx);
  EXPECT_EQ(mx, 4095.0);  // 12-bit values in a 16-bit container

  SimOptions bo = small_options(false, false);
  bo.sensor = SensorKind::kBayerRggb;
  auto bayer = make_rig(bo);
  show(*bayer, 0, uniform(layer_size(*bayer, 0), 0, 0, 255));
  capture::CameraSettings bs;
  auto fb = grab_one(*bayer, bs);
  ASSERT_TRUE(fb.ok()) << fb.status().to_string();
  ASSERT_EQ(fb->image.type(), CV_8UC3);
  EXPECT_EQ(fb->source_format, capture::PixelFormat::kBayerRG8);
  const cv::Scalar m = cv::mean(fb->image(cv::Rect(60, 30, 60, 40)));
  EXPECT_GT(m[2], 100.0);  // red
  EXPECT_LT(m[1], 0.1 * m[2]);
  EXPECT_LT(m[0], 0.1 * m[2]);
  // A blue field comes out blue: the mosaic's phase is right.
  show(*bayer, 0, uniform(layer_size(*bayer, 0), 255, 0, 0));
  const cv::Scalar mb = cv::mean(grab_one(*bayer, bs)->image(cv::Rect(60, 30, 60, 40)));
  EXPECT_GT(mb[0], 100.0);
  EXPECT_LT(mb[2], 0.1 * mb[0]);
}

TEST(SimSensorTest, NoiseStatisticsMatchTheModel) {
  auto rig = make_rig(small_options(false, true));
  show(*rig, 0, uniform(layer_size(*rig, 0), 150, 150, 150));
  const cv::Rect flat(40, 20, 112, 68);
  const double nits = cv::mean(*rig->render_luminance({0.0, 1.0}, flat))[0];
  const CameraTruth& ct = rig->truth().camera;
  capture::CameraSettings s;
  s.pixel_format = capture::PixelFormat::kMono16;
  s.exposure_us = 8000;
  s.region = flat;
  auto cam = rig->camera();
  ASSERT_TRUE(cam->configure(s).ok());
  ASSERT_TRUE(cam->start().ok());
  auto a = cam->grab(std::chrono::milliseconds(100)), b = cam->grab(std::chrono::milliseconds(100));
  ASSERT_TRUE(a.ok() && b.ok());
  // The difference of two frames removes any fixed pattern: its variance is twice the temporal one.
  cv::Mat fa, fb, diff;
  a->image.convertTo(fa, CV_64F);
  b->image.convertTo(fb, CV_64F);
  diff = fa - fb;
  cv::Scalar mean, sd;
  cv::meanStdDev(diff, mean, sd);
  const double e = nits * 8000e-6 * ct.electrons_per_nit_s;
  const double g = 4095.0 / ct.full_well_e;
  const double expected_var = (e + ct.read_noise_e * ct.read_noise_e) * g * g + 1.0 / 12.0;
  EXPECT_NEAR(sd[0] * sd[0] / 2.0, expected_var, 0.06 * expected_var);
  EXPECT_NEAR(mean[0], 0.0, 0.1);
  EXPECT_NEAR(cv::mean(fa)[0], e * g, 0.5);
}

TEST(SimSensorTest, RegionCropsTheSameFrame) {
  auto rig = make_rig(small_options(true, true));
  show(*rig, 0, random_texture(layer_size(*rig, 0), 4));
  capture::CameraSettings s;
  s.pixel_format = capture::PixelFormat::kMono16;
  auto full = grab_one(*rig, s);
  ASSERT_TRUE(full.ok());
  auto rig2 = make_rig(small_options(true, true));
  show(*rig2, 0, random_texture(layer_size(*rig2, 0), 4));
  s.region = cv::Rect(30, 20, 40, 30);
  auto crop = grab_one(*rig2, s);
  ASSERT_TRUE(crop.ok());
  EXPECT_EQ(cv::norm(full->image(*s.region), crop->image, cv::NORM_INF), 0.0);
}

// ------------------------------------------------------------------------------------------------

TEST(SimTriggerTest, SoftwareTriggerAndTimeout) {
  auto rig = make_rig(small_options());
  auto cam = rig->camera();
  capture::CameraSettings s;
  s.trigger = capture::TriggerMode::kSoftware;
  ASSERT_TRUE(cam->configure(s).ok());
  EXPECT_EQ(cam->grab(std::chrono::milliseconds(1)).status().code(), ErrorCode::kFailedPrecondition);
  ASSERT_TRUE(cam->start().ok());
  auto none = cam->grab(std::chrono::milliseconds(5));
  EXPECT_EQ(none.status().code(), ErrorCode::kTimeout);
  EXPECT_EQ(cam->stats().timeouts, 1u);
  ASSERT_TRUE(cam->trigger().ok());
  EXPECT_TRUE(cam->grab(std::chrono::milliseconds(5)).ok());
  EXPECT_EQ(cam->stats().frames, 1u);
  ASSERT_TRUE(cam->stop().ok());
}

TEST(SimTriggerTest, HardwareTriggerFromAnotherThreadReleasesOneFrame) {
  auto rig = make_rig(small_options());
  auto cam = rig->camera();
  capture::CameraSettings s;
  s.trigger = capture::TriggerMode::kHardware;
  s.trigger_source = "Line0";
  ASSERT_TRUE(cam->configure(s).ok());
  ASSERT_TRUE(cam->start().ok());
  std::thread pulse([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    rig->hardware_trigger();
  });
  auto f = cam->grab(std::chrono::milliseconds(2000));
  pulse.join();
  EXPECT_TRUE(f.ok()) << f.status().to_string();
  EXPECT_EQ(cam->grab(std::chrono::milliseconds(5)).status().code(), ErrorCode::kTimeout);
  EXPECT_EQ(cam->trigger().code(), ErrorCode::kUnsupported);
  ASSERT_TRUE(cam->stop().ok());
}

// ------------------------------------------------------------------------------------------------

void expect_refused(const Status& st, ErrorCode code, const std::string& mentions) {
  EXPECT_EQ(st.code(), code) << st.to_string();
  EXPECT_NE(st.message().find(mentions), std::string::npos) << st.to_string();
}

TEST(SimBadInputTest, CameraSettingsAreRefusedWithTheirName) {
  SimOptions bo = small_options();
  bo.sensor = SensorKind::kBayerRggb;
  auto rig = make_rig(small_options());
  auto bayer = make_rig(bo);
  auto cam = rig->camera();
  auto bcam = bayer->camera();
  auto with = [](auto set) {
    capture::CameraSettings s;
    set(s);
    return s;
  };
  expect_refused(cam->configure(with([](auto& s) { s.exposure_us = -1; })), ErrorCode::kInvalidArgument, "ExposureTime");
  expect_refused(cam->configure(with([](auto& s) { s.exposure_us = NAN; })), ErrorCode::kInvalidArgument, "ExposureTime");
  expect_refused(cam->configure(with([](auto& s) { s.gain_db = 30; })), ErrorCode::kInvalidArgument, "Gain");
  expect_refused(cam->configure(with([](auto& s) { s.pixel_format = capture::PixelFormat::kYuyv; })),
                 ErrorCode::kUnsupported, "YUYV");
  expect_refused(cam->configure(with([](auto& s) { s.pixel_format = capture::PixelFormat::kBayerRG8; })),
                 ErrorCode::kUnsupported, "Mono8");
  expect_refused(bcam->configure(with([](auto& s) { s.pixel_format = capture::PixelFormat::kMono8; })),
                 ErrorCode::kUnsupported, "BayerRG8");
  expect_refused(cam->configure(with([](auto& s) { s.region = cv::Rect(250, 0, 20, 10); })), ErrorCode::kInvalidArgument,
                 "region");
  expect_refused(bcam->configure(with([](auto& s) { s.region = cv::Rect(1, 0, 20, 10); })), ErrorCode::kInvalidArgument,
                 "even");
  expect_refused(cam->configure(with([](auto& s) { s.focus_d = -0.5; })), ErrorCode::kInvalidArgument, "focus_d");
  expect_refused(cam->configure(with([](auto& s) {
                   s.trigger = capture::TriggerMode::kHardware;
                   s.trigger_source = "Software";
                 })),
                 ErrorCode::kInvalidArgument, "Line0");
  expect_refused(cam->configure(with([](auto& s) { s.buffer_count = 0; })), ErrorCode::kInvalidArgument, "buffer_count");
  // A refused setting changes nothing.
  EXPECT_EQ(cam->info().exposure_us, 10000.0);
  // Format and region are locked while acquiring; exposure is not.
  ASSERT_TRUE(cam->start().ok());
  expect_refused(cam->configure(with([](auto& s) { s.pixel_format = capture::PixelFormat::kMono16; })),
                 ErrorCode::kFailedPrecondition, "stop first");
  EXPECT_TRUE(cam->configure(with([](auto& s) { s.exposure_us = 2000; })).ok());
  EXPECT_EQ(cam->start().code(), ErrorCode::kFailedPrecondition);
  EXPECT_EQ(cam->trigger().code(), ErrorCode::kUnsupported);
}

TEST(SimBadInputTest, PanelFramesOptionsAndSpecs) {
  auto rig = make_rig(small_options());
  auto panel = rig->panel(0);
  ASSERT_TRUE(panel.ok());
  expect_refused((*panel)->show(cv::Mat::zeros(350, 700, CV_32FC3)), ErrorCode::kInvalidArgument, "CV_8UC3");
  expect_refused((*panel)->show(cv::Mat::zeros(100, 350, CV_8UC3)), ErrorCode::kInvalidArgument, "700x350");
  expect_refused((*panel)->show(cv::Mat()), ErrorCode::kInvalidArgument, "empty");
  EXPECT_EQ(rig->panel(2).status().code(), ErrorCode::kNotFound);
  expect_refused(rig->set_panel_brightness(0, 1.5), ErrorCode::kInvalidArgument, "[0, 1]");
  expect_refused(rig->set_panel_brightness(3, 0.5), ErrorCode::kInvalidArgument, "layer 3");
  expect_refused(rig->render_luminance({95.0, 1.0}).status(), ErrorCode::kOutOfRange, "turn");

  SimOptions o = small_options();
  o.pupil_samples = 0;
  expect_refused(SimRig::create(o).status(), ErrorCode::kInvalidArgument, "pupil_samples");
  o = small_options();
  o.f_number = 0;
  expect_refused(SimRig::create(o).status(), ErrorCode::kInvalidArgument, "f_number");
  o = small_options();
  o.sensor = SensorKind::kBayerRggb;
  o.sensor_width_px = 255;
  expect_refused(SimRig::create(o).status(), ErrorCode::kInvalidArgument, "even");
  o = small_options();
  o.layers.layers[0].depth_d = -1;
  expect_refused(SimRig::create(o).status(), ErrorCode::kInvalidArgument, "depth_d");

  auto spec = parse_sim_spec("sim:seed=12,eye,noise=off,bayer");
  ASSERT_TRUE(spec.ok()) << spec.status().to_string();
  EXPECT_EQ(spec->seed, 12u);
  EXPECT_TRUE(spec->eye);
  EXPECT_FALSE(spec->noise);
  EXPECT_TRUE(spec->imperfections);
  EXPECT_EQ(spec->sensor, SensorKind::kBayerRggb);
  EXPECT_TRUE(parse_sim_spec("sim").ok());
  expect_refused(parse_sim_spec("sim:seed=-3").status(), ErrorCode::kInvalidArgument, "seed");
  expect_refused(parse_sim_spec("sim:noise=maybe").status(), ErrorCode::kInvalidArgument, "on or off");
  expect_refused(parse_sim_spec("sim:colour").status(), ErrorCode::kInvalidArgument, "unknown item 'colour'");
  expect_refused(parse_sim_spec("aravis:1").status(), ErrorCode::kInvalidArgument, "must start with 'sim'");
}

}  // namespace
}  // namespace fro::sim
