// The simulated rig: two panels floated by a holographic lens with known imperfections, seen by the
// rig camera on its rotation stage (docs/SIM.md; physics in optics.md). It sits behind the same
// interfaces as the hardware (display::Panel, capture::Camera) and registers them under "sim:".
//
// Everything is deterministic from SimOptions::seed: the hidden imperfections (SimTruth) and the
// camera noise (seeded per frame id). Tests and reports may read the truth through SimRig::truth();
// the code under test talks only to the interfaces and never does.
#pragma once

#include <array>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "capture/camera.h"
#include "core/status.h"
#include "display/gamma.h"
#include "display/panel.h"
#include "optics/layer_stack.h"
#include "optics/sampling.h"
#include "optics/viewer.h"

namespace fro::sim {

// The camera's colour filter: a mono sensor, or an RGGB Bayer mosaic (delivered demosaiced, as
// capture/camera.h requires).
enum class SensorKind { kMono, kBayerRggb };

// How a capture is rendered. kFast: per layer and colour, a defocus blur in panel space followed by
// the exact chief-ray warp into the sensor (docs/SIM.md gives its error against the trace). kRayTrace:
// every pupil sample traced to every layer, per pixel (optics.md's ray-approximated PSF); slow, the
// reference.
enum class RenderMode { kFast, kRayTrace };

// An optional see-through background: a linear BGR image (CV_32FC3, 0..1) standing at depth_d,
// spanning fov as seen from the resting pupil, at `luminance_nits` for 1.0.
struct Background {
  cv::Mat linear_bgr;
  double depth_d = 0.0;  // 0: at infinity
  double fov_x_deg = 60.0, fov_y_deg = 40.0;
  double luminance_nits = 50.0;
};

struct SimOptions {
  uint64_t seed = 1;
  bool imperfections = true;  // off: the truth equals the nominal rig exactly
  bool noise = true;          // off: no photon or read noise (quantisation stays)
  bool eye = false;           // the "eye" variant: the rotation axis 12.5 mm behind the pupil, not 35 mm

  // The nominal display, as the rig config states it (the truth adds depth errors to it).
  optics::LayerStack layers = optics::LayerStack::paper_system2();

  // The camera: a 12 mm lens at f/2.8 and a 1/2" 16:9 sensor (6.4 x 3.6 mm active), 1280 x 720.
  double focal_length_mm = 12.0;
  double f_number = 2.8;
  double sensor_width_mm = 6.4, sensor_height_mm = 3.6;
  int sensor_width_px = 1280, sensor_height_px = 720;
  SensorKind sensor = SensorKind::kMono;
  int pupil_samples = 11;  // per side of the pupil grid (optics::pupil_samples)
  RenderMode render = RenderMode::kFast;
  // kFast blurs the panel on a grid this many times finer than its pixels (1: at panel resolution,
  // faster, about 6 dB further from the ray trace on fine texture; docs/SIM.md).
  int blur_oversampling = 2;
  double frame_rate_hz = 30.0;  // the device clock of free-run frames (timestamps are simulated)

  std::optional<Background> background;
  // Panels the beam splitter mirrors left-right (indexed by layer; missing entries: not mirrored). The
  // display pipeline's PanelOutputConfig::mirror_x must match for the image to come out upright.
  std::vector<bool> mirror_x;
  display::TransferFunction panel_transfer = display::TransferFunction::kSrgb;

  // The sensor as an ImageSampling: fov = 2 atan(size / 2 f) on each axis.
  optics::ImageSampling sensor_sampling() const;
  // The nominal camera (what the rig config says): rig_camera() with this lens, axis 35 or 12.5 mm.
  optics::ViewerModel nominal_camera() const;
};

Status validate(const SimOptions& options);

// Parses a rig spec "sim", "sim:seed=3", "sim:seed=3,eye,noise=off,imperfections=off,bayer" into
// options (keys: seed, eye, noise, imperfections, bayer|mono, fast|raytrace). Unknown keys are refused.
Result<SimOptions> parse_sim_spec(const std::string& spec);

// How the optics image one colour channel of one layer, relative to the reference channel green, in
// panel pixels about the panel centre k = ((W - 1) / 2, (H - 1) / 2) (docs/ALIGNMENT.md):
// the content shown at panel pixel x appears at y = k + m (x - k) + t.
struct ChannelImaging {
  double magnification_x = 1.0, magnification_y = 1.0;  // m
  double offset_x_px = 0.0, offset_y_px = 0.0;          // t
};

struct LayerTruth {
  double depth_error_d = 0.0;  // the virtual image stands at nominal + error diopters
  double rotation_deg = 0.0;   // of the whole layer's image about k, counter-clockwise as seen (all channels)
  // Indexed by display::Channel (r, g, b; display::bgr_index() gives the image plane); green is the
  // identity by definition.
  std::array<ChannelImaging, 3> channel;
  double black_level_nits = 0.0;    // light of a pixel showing 0
  double max_luminance_nits = 0.0;  // light of a pixel showing 255 (above the black level)
  // The panel decodes a code c to linear light decode(c / 255), display/gamma.h (sRGB by default).
  display::TransferFunction transfer = display::TransferFunction::kSrgb;
};

struct CameraTruth {
  double axis_distance_m = 0.035;      // the true rotation-axis distance behind the entrance pupil
  double stage_angle_offset_deg = 0.0; // camera turn = true mechanical stage angle + offset
  // Photometry and noise: electrons = luminance [nits] * exposure [s] * electrons_per_nit_s (the
  // lens's f-number folded in); DN = electrons * gain * max_dn / full_well_e.
  double electrons_per_nit_s = 4000.0;
  double full_well_e = 10000.0;
  double read_noise_e = 0.0;  // rms, Gaussian
  bool photon_noise = false;  // Poisson, as a Gaussian of variance = electrons
};

struct SimTruth {
  uint64_t seed = 0;
  std::vector<LayerTruth> layers;  // one per nominal layer
  CameraTruth camera;

  // Deterministic from the seed. With imperfections off, every layer has no depth error, identity
  // channels, no rotation, and nominal photometry; the axis is exactly 35 (or 12.5) mm and the
  // stage offset 0. With noise off, read and photon noise are zero.
  static SimTruth from_seed(uint64_t seed, const SimOptions& options);

  double true_depth_d(size_t layer, const optics::LayerStack& nominal) const {
    return nominal.layers[layer].depth_d + layers[layer].depth_error_d;
  }
  nlohmann::json to_json() const;  // for reports that show the truth beside an estimate
};

// What one render sees: the camera turn and focus.
struct ViewState {
  double camera_turn_deg = 0.0;  // true turn of the camera about its axis (stage angle + offset)
  double focus_d = 1.0;
};

class SimRig : public std::enable_shared_from_this<SimRig> {
 public:
  static Result<std::shared_ptr<SimRig>> create(const SimOptions& options);

  const SimOptions& options() const { return options_; }
  // The hidden truth. Tests and reports only: the code under test never reads it.
  const SimTruth& truth() const { return truth_; }

  // The backends, behind their interfaces. panel(j) shows on layer j; the camera is the one rig
  // camera (several handles share its settings and frame counter).
  Result<std::unique_ptr<display::Panel>> panel(int layer);
  std::unique_ptr<capture::Camera> camera();

  // The stage. The firmware's simulated stage provides the true mechanical angle; by default it is a
  // settable constant (0 deg).
  void set_stage_angle_source(std::function<double()> true_mechanical_angle_deg);
  void set_stage_angle_deg(double true_mechanical_angle_deg);
  double stage_angle_deg() const;  // the true mechanical angle now (from the source)

  // Panel brightness per layer (the firmware's command), as a fraction 0..1 of max luminance.
  Status set_panel_brightness(int layer, double fraction);
  // A hardware trigger pulse (the firmware's frame sync): releases one frame in TriggerMode kHardware.
  void hardware_trigger();

  // The display-encoded images the panels show now (CV_8UC3 BGR), after their last commit.
  cv::Mat shown_image(int layer) const;

  // The light reaching each sensor pixel, in nits (CV_32FC3 BGR, before the colour filter, noise and
  // quantisation), for a view state; `region` crops the sensor. For tests and the benchmarks.
  Result<cv::Mat> render_luminance(const ViewState& view, std::optional<cv::Rect> region = std::nullopt,
                                   std::optional<RenderMode> mode = std::nullopt) const;

  ~SimRig();
  SimRig(const SimRig&) = delete;
  SimRig& operator=(const SimRig&) = delete;

  struct Impl;  // panels, camera state, render caches (sim/rig.cpp)

 private:
  SimRig(SimOptions options, SimTruth truth);

  SimOptions options_;
  SimTruth truth_;
  std::unique_ptr<Impl> impl_;
  friend class SimCamera;  // the backends (sim/rig.cpp) share the rig's state
  friend class SimPanel;
};

// Registers the "sim" camera ("sim:") and panels ("sim:0", "sim:1") of one rig.
void add_backends(std::shared_ptr<SimRig> rig, capture::CameraRegistry& cameras, display::PanelRegistry& panels);

// Light of a display-encoded code under a layer's photometry, in nits, at full brightness.
inline double panel_luminance_nits(const LayerTruth& t, uint8_t code) {
  return t.black_level_nits + t.max_luminance_nits * display::decode_8bit(code, t.transfer);
}

}  // namespace fro::sim
