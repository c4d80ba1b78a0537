#include "sim/rig.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <string>

#include "display/alignment.h"
#include "sim/rig_internal.h"

namespace fro::sim {

using internal::CameraState;
using internal::RenderLayer;

// ---------------------------------------------------------------------------------------------
// Options

optics::ImageSampling SimOptions::sensor_sampling() const {
  const double fx = 2.0 * std::atan(sensor_width_mm / (2.0 * focal_length_mm));
  const double fy = 2.0 * std::atan(sensor_height_mm / (2.0 * focal_length_mm));
  return {sensor_width_px, sensor_height_px, optics::rad_to_deg(fx), optics::rad_to_deg(fy)};
}

optics::ViewerModel SimOptions::nominal_camera() const {
  optics::ViewerModel v;
  v.pupil_radius_m = focal_length_mm / 1000.0 / (2.0 * f_number);
  v.retina_distance_m = focal_length_mm / 1000.0;
  v.axis_distance_m = eye ? 0.0125 : 0.035;
  return v;
}

namespace {

Status check_positive(double x, const char* name) {
  if (!std::isfinite(x) || x <= 0) return InvalidArgument(std::string(name) + " must be finite and > 0, got " + std::to_string(x));
  return Status::Ok();
}

}  // namespace

Status validate(const SimOptions& o) {
  FRO_RETURN_IF_ERROR(optics::validate(o.layers).with_context("sim options: layers"));
  FRO_RETURN_IF_ERROR(check_positive(o.focal_length_mm, "sim options: focal_length_mm"));
  FRO_RETURN_IF_ERROR(check_positive(o.f_number, "sim options: f_number"));
  FRO_RETURN_IF_ERROR(check_positive(o.sensor_width_mm, "sim options: sensor_width_mm"));
  FRO_RETURN_IF_ERROR(check_positive(o.sensor_height_mm, "sim options: sensor_height_mm"));
  FRO_RETURN_IF_ERROR(check_positive(o.frame_rate_hz, "sim options: frame_rate_hz"));
  constexpr int kMaxSensorPx = 8192;
  if (o.sensor_width_px <= 0 || o.sensor_height_px <= 0 || o.sensor_width_px > kMaxSensorPx ||
      o.sensor_height_px > kMaxSensorPx)
    return InvalidArgument("sim options: sensor resolution must be 1.." + std::to_string(kMaxSensorPx) + " per axis, got " +
                           std::to_string(o.sensor_width_px) + "x" + std::to_string(o.sensor_height_px));
  if (o.sensor == SensorKind::kBayerRggb && (o.sensor_width_px % 2 || o.sensor_height_px % 2))
    return InvalidArgument("sim options: a Bayer sensor needs an even resolution, got " + std::to_string(o.sensor_width_px) +
                           "x" + std::to_string(o.sensor_height_px));
  FRO_RETURN_IF_ERROR(optics::validate(o.sensor_sampling(), "sim options: sensor"));
  if (o.pupil_samples < 1 || o.pupil_samples > 64)
    return InvalidArgument("sim options: pupil_samples must be 1..64 per side, got " + std::to_string(o.pupil_samples));
  if (o.blur_oversampling < 1 || o.blur_oversampling > 4)
    return InvalidArgument("sim options: blur_oversampling must be 1..4, got " + std::to_string(o.blur_oversampling));
  if (o.mirror_x.size() > o.layers.layers.size())
    return InvalidArgument("sim options: mirror_x names " + std::to_string(o.mirror_x.size()) + " panels, the rig has " +
                           std::to_string(o.layers.layers.size()));
  if (o.layers.blend != optics::LayerBlend::kAdditive)
    return Unsupported("sim options: the simulated optics combine layers additively (a beam splitter); attenuating "
                       "layers are not simulated");
  // Every plane must stand in front of the turned camera's pupil (the turn moves it by up to 2 r).
  const double r = o.nominal_camera().axis_distance_m * 1.2;
  for (size_t j = 0; j < o.layers.layers.size(); ++j) {
    if (o.layers.layers[j].depth_d * 2.0 * r >= 1.0)
      return OutOfRange("sim options: layer " + std::to_string(j) + " at " + std::to_string(o.layers.layers[j].depth_d) +
                        " D stands too close to the camera's rotation axis");
  }
  if (o.background) {
    const Background& b = *o.background;
    if (b.linear_bgr.empty() || b.linear_bgr.type() != CV_32FC3)
      return InvalidArgument("sim options: background.linear_bgr must be a non-empty CV_32FC3 image");
    if (!std::isfinite(b.depth_d) || b.depth_d < 0 || b.depth_d * 2.0 * r >= 1.0)
      return InvalidArgument("sim options: background.depth_d must be finite, >= 0 and beyond the camera, got " +
                             std::to_string(b.depth_d));
    FRO_RETURN_IF_ERROR(optics::validate(optics::ImageSampling{b.linear_bgr.cols, b.linear_bgr.rows, b.fov_x_deg, b.fov_y_deg},
                                         "sim options: background"));
    if (!std::isfinite(b.luminance_nits) || b.luminance_nits < 0)
      return InvalidArgument("sim options: background.luminance_nits must be >= 0, got " + std::to_string(b.luminance_nits));
  }
  return Status::Ok();
}

Result<SimOptions> parse_sim_spec(const std::string& spec) {
  SimOptions o;
  std::string rest;
  if (spec == "sim") return o;
  if (spec.rfind("sim:", 0) != 0) return InvalidArgument("sim spec '" + spec + "': must start with 'sim' (e.g. sim:seed=3,eye)");
  rest = spec.substr(4);
  size_t pos = 0;
  while (pos <= rest.size() && !rest.empty()) {
    const size_t comma = rest.find(',', pos);
    const std::string item = rest.substr(pos, comma == std::string::npos ? std::string::npos : comma - pos);
    const size_t eq = item.find('=');
    const std::string key = item.substr(0, eq);
    const std::string value = eq == std::string::npos ? "" : item.substr(eq + 1);
    auto on_off = [&](bool* out) -> Status {
      if (value == "on" || value == "1" || value == "true") *out = true;
      else if (value == "off" || value == "0" || value == "false") *out = false;
      else return InvalidArgument("sim spec '" + spec + "': " + key + " must be on or off, got '" + value + "'");
      return Status::Ok();
    };
    if (key == "seed") {
      char* end = nullptr;
      errno = 0;
      const unsigned long long s = std::strtoull(value.c_str(), &end, 10);
      if (value.empty() || value[0] == '-' || *end != '\0' || errno == ERANGE)
        return InvalidArgument("sim spec '" + spec + "': seed must be a non-negative integer, got '" + value + "'");
      o.seed = s;
    } else if (key == "eye" && value.empty()) {
      o.eye = true;
    } else if (key == "noise") {
      FRO_RETURN_IF_ERROR(on_off(&o.noise));
    } else if (key == "imperfections") {
      FRO_RETURN_IF_ERROR(on_off(&o.imperfections));
    } else if (key == "bayer" && value.empty()) {
      o.sensor = SensorKind::kBayerRggb;
    } else if (key == "mono" && value.empty()) {
      o.sensor = SensorKind::kMono;
    } else if (key == "raytrace" && value.empty()) {
      o.render = RenderMode::kRayTrace;
    } else if (key == "fast" && value.empty()) {
      o.render = RenderMode::kFast;
    } else {
      return InvalidArgument("sim spec '" + spec + "': unknown item '" + item +
                             "' (known: seed=N, eye, noise=on|off, imperfections=on|off, bayer, mono, fast, raytrace)");
    }
    if (comma == std::string::npos) break;
    pos = comma + 1;
  }
  return o;
}

// ---------------------------------------------------------------------------------------------
// Truth

namespace {

class TruthRng {
 public:
  explicit TruthRng(uint64_t seed) : state_(seed ^ 0x5A17C0FFEE123457ull) {}
  double uniform() { return (internal::splitmix64(state_) >> 11) * (1.0 / 9007199254740992.0); }
  double uniform(double lo, double hi) { return lo + (hi - lo) * uniform(); }
  // Box-Muller, clipped to +-3 sigma so no seed draws a wild rig.
  double normal(double sigma) {
    const double u1 = std::max(uniform(), 1e-300), u2 = uniform();
    const double z = std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * optics::kPi * u2);
    return sigma * std::clamp(z, -3.0, 3.0);
  }

 private:
  uint64_t state_;
};

// The nominal photometry of the panels and the camera (docs/SIM.md).
constexpr double kNominalMaxNits = 150.0;
constexpr double kNominalBlackNits = 0.3;
constexpr double kReadNoiseE = 5.0;

}  // namespace

SimTruth SimTruth::from_seed(uint64_t seed, const SimOptions& options) {
  SimTruth t;
  t.seed = seed;
  TruthRng rng(seed);
  const bool imp = options.imperfections;
  for (size_t j = 0; j < options.layers.layers.size(); ++j) {
    LayerTruth L;
    // Every draw happens whether or not it is used, so switching imperfections off changes nothing
    // else (the noise stream, the other layers).
    const double depth_err = rng.normal(0.015);
    const double rot = rng.normal(0.1);
    const double m_red = 1.0 + rng.uniform(0.002, 0.006), m_blue = 1.0 - rng.uniform(0.002, 0.006);
    const double aniso_red = rng.normal(2e-4), aniso_blue = rng.normal(2e-4);
    const double t_red_x = rng.normal(0.8), t_red_y = rng.normal(0.8);
    const double t_blue_x = rng.normal(0.8), t_blue_y = rng.normal(0.8);
    const double max_scale = rng.uniform(0.88, 1.12), black_scale = rng.uniform(0.5, 1.5);
    L.transfer = options.panel_transfer;
    L.max_luminance_nits = kNominalMaxNits;
    L.black_level_nits = kNominalBlackNits;
    if (imp) {
      L.depth_error_d = depth_err;
      L.rotation_deg = rot;
      L.channel[static_cast<int>(display::Channel::kR)] = {m_red, m_red + aniso_red, t_red_x, t_red_y};
      L.channel[static_cast<int>(display::Channel::kB)] = {m_blue, m_blue + aniso_blue, t_blue_x, t_blue_y};
      L.max_luminance_nits *= max_scale;
      L.black_level_nits *= black_scale;
    }
    t.layers.push_back(L);
  }
  const double nominal_axis = options.nominal_camera().axis_distance_m;
  const double axis_scale = rng.uniform(-1.0, 1.0);
  const double offset = rng.uniform(-0.5, 0.5);
  t.camera.axis_distance_m = nominal_axis;
  if (imp) {
    // Up to +-3 mm on the 35 mm camera, +-1 mm on the eye.
    t.camera.axis_distance_m += axis_scale * (options.eye ? 0.001 : 0.003);
    t.camera.stage_angle_offset_deg = offset;
  }
  if (options.noise) {
    t.camera.read_noise_e = kReadNoiseE;
    t.camera.photon_noise = true;
  }
  return t;
}

nlohmann::json SimTruth::to_json() const {
  nlohmann::json layers_json = nlohmann::json::array();
  for (const LayerTruth& L : layers) {
    nlohmann::json ch;
    for (display::Channel c : display::kChannels) {
      const ChannelImaging& ci = L.channel[static_cast<int>(c)];
      ch[display::channel_name(c)] = {{"magnification", {ci.magnification_x, ci.magnification_y}},
                                      {"offset_px", {ci.offset_x_px, ci.offset_y_px}}};
    }
    layers_json.push_back({{"depth_error_d", L.depth_error_d},
                           {"rotation_deg", L.rotation_deg},
                           {"channels", ch},
                           {"black_level_nits", L.black_level_nits},
                           {"max_luminance_nits", L.max_luminance_nits},
                           {"transfer", display::transfer_function_name(L.transfer)}});
  }
  return {{"seed", seed},
          {"layers", layers_json},
          {"camera",
           {{"axis_mm", camera.axis_distance_m * 1000.0},
            {"stage_angle_offset_deg", camera.stage_angle_offset_deg},
            {"electrons_per_nit_s", camera.electrons_per_nit_s},
            {"full_well_e", camera.full_well_e},
            {"read_noise_e", camera.read_noise_e},
            {"photon_noise", camera.photon_noise}}}};
}

// ---------------------------------------------------------------------------------------------
// The rig

struct SimRig::Impl {
  mutable std::mutex mutex;
  std::vector<cv::Mat> pending, shown;  // display-encoded CV_8UC3 per layer
  std::vector<double> brightness;
  std::function<double()> stage_source;
  double stage_constant_deg = 0.0;
  uint64_t panel_generation = 0;

  // Emitted light per layer, rebuilt when the panels or their brightness change.
  uint64_t layers_generation = ~0ull;
  std::vector<RenderLayer> layers;

  // The last render, reused while nothing changed (frame averaging captures one view many times).
  struct RenderKey {
    uint64_t generation;
    double turn, focus;
    cv::Rect region;
    RenderMode mode;
    bool operator==(const RenderKey&) const = default;
  };
  std::optional<RenderKey> last_key;
  cv::Mat last_luminance;

  CameraState camera;
};

SimRig::SimRig(SimOptions options, SimTruth truth)
    : options_(std::move(options)), truth_(std::move(truth)), impl_(std::make_unique<Impl>()) {
  const size_t n = options_.layers.layers.size();
  impl_->brightness.assign(n, 1.0);
  for (size_t j = 0; j < n; ++j) {
    const auto& s = options_.layers.layers[j].sampling;
    impl_->shown.push_back(cv::Mat::zeros(s.height, s.width, CV_8UC3));
    impl_->pending.push_back(impl_->shown.back());
  }
  impl_->camera.region = cv::Rect(0, 0, options_.sensor_width_px, options_.sensor_height_px);
  impl_->camera.format =
      options_.sensor == SensorKind::kMono ? capture::PixelFormat::kMono8 : capture::PixelFormat::kBayerRG8;
}

SimRig::~SimRig() = default;

Result<std::shared_ptr<SimRig>> SimRig::create(const SimOptions& options) {
  FRO_RETURN_IF_ERROR(validate(options));
  SimTruth truth = SimTruth::from_seed(options.seed, options);
  return std::shared_ptr<SimRig>(new SimRig(options, std::move(truth)));
}

void SimRig::set_stage_angle_source(std::function<double()> source) {
  std::lock_guard lock(impl_->mutex);
  impl_->stage_source = std::move(source);
}

void SimRig::set_stage_angle_deg(double angle) {
  std::lock_guard lock(impl_->mutex);
  impl_->stage_source = nullptr;
  impl_->stage_constant_deg = angle;
}

double SimRig::stage_angle_deg() const {
  std::function<double()> source;
  {
    std::lock_guard lock(impl_->mutex);
    if (!impl_->stage_source) return impl_->stage_constant_deg;
    source = impl_->stage_source;
  }
  return source();  // outside the lock: the stage may take its own
}

Status SimRig::set_panel_brightness(int layer, double fraction) {
  if (layer < 0 || layer >= static_cast<int>(options_.layers.layers.size()))
    return InvalidArgument("panel brightness: layer " + std::to_string(layer) + " does not exist (the rig has " +
                           std::to_string(options_.layers.layers.size()) + ")");
  if (!std::isfinite(fraction) || fraction < 0 || fraction > 1)
    return InvalidArgument("panel brightness: must be in [0, 1], got " + std::to_string(fraction));
  std::lock_guard lock(impl_->mutex);
  impl_->brightness[layer] = fraction;
  ++impl_->panel_generation;
  return Status::Ok();
}

void SimRig::hardware_trigger() {
  CameraState& cam = impl_->camera;
  std::lock_guard lock(cam.mutex);
  if (cam.started && cam.trigger == capture::TriggerMode::kHardware) {
    ++cam.pending_triggers;
    cam.triggered.notify_all();
  }
}

cv::Mat SimRig::shown_image(int layer) const {
  std::lock_guard lock(impl_->mutex);
  if (layer < 0 || layer >= static_cast<int>(impl_->shown.size())) return {};
  return impl_->shown[layer].clone();
}

namespace {

// The affine map (panel pixel -> apparent position on the plane) of one channel of one layer, as a
// 3x3 matrix: y = G(A_c(x)), A_c(x) = k + m (x - k) + t, G(z) = k + Rot(phi) (z - k); a mirrored
// panel's column is flipped first.
cv::Matx33d panel_to_apparent(const LayerTruth& L, display::Channel c, cv::Size size, bool mirror_x) {
  const double kx = (size.width - 1) / 2.0, ky = (size.height - 1) / 2.0;
  const ChannelImaging& ci = L.channel[static_cast<int>(c)];
  const cv::Matx33d mirror = mirror_x ? cv::Matx33d(-1, 0, size.width - 1, 0, 1, 0, 0, 0, 1) : cv::Matx33d::eye();
  const cv::Matx33d to_k(1, 0, -kx, 0, 1, -ky, 0, 0, 1), from_k(1, 0, kx, 0, 1, ky, 0, 0, 1);
  const cv::Matx33d A(ci.magnification_x, 0, ci.offset_x_px, 0, ci.magnification_y, ci.offset_y_px, 0, 0, 1);
  // Counter-clockwise as the viewer sees it, with rows growing downward.
  const double phi = optics::deg_to_rad(L.rotation_deg);
  const cv::Matx33d G(std::cos(phi), std::sin(phi), 0, -std::sin(phi), std::cos(phi), 0, 0, 0, 1);
  return from_k * G * A * to_k * mirror;
}

cv::Matx23d top_rows(const cv::Matx33d& m) {
  return cv::Matx23d(m(0, 0), m(0, 1), m(0, 2), m(1, 0), m(1, 1), m(1, 2));
}

}  // namespace

Result<cv::Mat> SimRig::render_luminance(const ViewState& view, std::optional<cv::Rect> region,
                                         std::optional<RenderMode> mode) const {
  if (!std::isfinite(view.camera_turn_deg) || std::abs(view.camera_turn_deg) >= 60.0)
    return OutOfRange("camera turn must be finite and within +-60 deg, got " + std::to_string(view.camera_turn_deg));
  if (!std::isfinite(view.focus_d) || view.focus_d < 0 || view.focus_d > 10.0)
    return InvalidArgument("camera focus_d must be in [0, 10] diopters, got " + std::to_string(view.focus_d));
  const cv::Rect full(0, 0, options_.sensor_width_px, options_.sensor_height_px);
  const cv::Rect roi = region.value_or(full);
  if (roi.width <= 0 || roi.height <= 0 || (roi & full) != roi)
    return InvalidArgument("region " + std::to_string(roi.x) + "," + std::to_string(roi.y) + " " + std::to_string(roi.width) +
                           "x" + std::to_string(roi.height) + " does not lie inside the " + std::to_string(full.width) +
                           "x" + std::to_string(full.height) + " sensor");

  std::vector<RenderLayer> layers;
  const RenderMode render_mode = mode.value_or(options_.render);
  Impl::RenderKey key;
  {
    std::lock_guard lock(impl_->mutex);
    key = {impl_->panel_generation, view.camera_turn_deg, view.focus_d, roi, render_mode};
    if (impl_->last_key && *impl_->last_key == key) return impl_->last_luminance.clone();
    if (impl_->layers_generation != impl_->panel_generation) {
      impl_->layers.clear();
      for (size_t j = 0; j < options_.layers.layers.size(); ++j) {
        const LayerTruth& L = truth_.layers[j];
        const auto table = display::decode_table(L.transfer);
        const float scale = static_cast<float>(L.max_luminance_nits * impl_->brightness[j]);
        const float black = static_cast<float>(L.black_level_nits);
        std::array<float, 256> nits_of_code;
        for (int c = 0; c < 256; ++c) nits_of_code[c] = black + scale * table[c];
        const cv::Mat& shown = impl_->shown[j];
        RenderLayer rl;
        rl.depth_d = truth_.true_depth_d(j, options_.layers);
        rl.sampling = options_.layers.layers[j].sampling;
        rl.nits.create(shown.size(), CV_32FC3);
        for (int y = 0; y < shown.rows; ++y) {
          const uint8_t* in = shown.ptr<uint8_t>(y);
          float* out = rl.nits.ptr<float>(y);
          for (int x = 0; x < shown.cols * 3; ++x) out[x] = nits_of_code[in[x]];
        }
        const bool mirror = j < options_.mirror_x.size() && options_.mirror_x[j];
        for (display::Channel c : display::kChannels) {
          const cv::Matx33d fwd = panel_to_apparent(L, c, shown.size(), mirror);
          rl.apparent_to_panel[display::bgr_index(c)] = top_rows(fwd.inv());
        }
        impl_->layers.push_back(std::move(rl));
      }
      if (options_.background) {
        const Background& b = *options_.background;
        RenderLayer rl;
        rl.depth_d = b.depth_d;
        rl.sampling = {b.linear_bgr.cols, b.linear_bgr.rows, b.fov_x_deg, b.fov_y_deg};
        rl.nits = b.linear_bgr * b.luminance_nits;
        for (auto& m : rl.apparent_to_panel) m = cv::Matx23d(1, 0, 0, 0, 1, 0);
        impl_->layers.push_back(std::move(rl));
      }
      impl_->layers_generation = impl_->panel_generation;
    }
    layers = impl_->layers;  // shallow: the Mats are shared, never written after they are built
  }
  optics::ViewerModel camera = options_.nominal_camera();
  camera.axis_distance_m = truth_.camera.axis_distance_m;
  cv::Mat out = internal::render(layers, camera, options_.sensor_sampling(), view, roi, render_mode, options_.pupil_samples,
                                 options_.blur_oversampling);
  std::lock_guard lock(impl_->mutex);
  impl_->last_key = key;
  impl_->last_luminance = out.clone();
  return out;
}

// ---------------------------------------------------------------------------------------------
// Panels

class SimPanel final : public display::Panel {
 public:
  SimPanel(std::shared_ptr<SimRig> rig, int layer, cv::Size size) : rig_(std::move(rig)), layer_(layer), size_(size) {}
  cv::Size size() const override { return size_; }

  Status show(const cv::Mat& encoded) override {
    const std::string name = "sim panel " + std::to_string(layer_);
    if (encoded.empty()) return InvalidArgument(name + ": the frame is empty");
    if (encoded.type() != CV_8UC3)
      return InvalidArgument(name + ": frames must be CV_8UC3 (display-encoded BGR), got OpenCV type " +
                             std::to_string(encoded.type()));
    if (encoded.size() != size_)
      return InvalidArgument(name + ": frame is " + std::to_string(encoded.cols) + "x" + std::to_string(encoded.rows) +
                             ", the panel is " + std::to_string(size_.width) + "x" + std::to_string(size_.height));
    cv::Mat copy = encoded.clone();
    std::lock_guard lock(rig_->impl_->mutex);
    rig_->impl_->pending[layer_] = std::move(copy);
    return Status::Ok();
  }

  Status commit() override {
    SimRig::Impl& impl = *rig_->impl_;
    std::lock_guard lock(impl.mutex);
    if (impl.shown[layer_].data != impl.pending[layer_].data) {
      impl.shown[layer_] = impl.pending[layer_];
      ++impl.panel_generation;
    }
    return Status::Ok();
  }

 private:
  std::shared_ptr<SimRig> rig_;
  int layer_;
  cv::Size size_;
};

Result<std::unique_ptr<display::Panel>> SimRig::panel(int layer) {
  if (layer < 0 || layer >= static_cast<int>(options_.layers.layers.size()))
    return NotFound("sim panel " + std::to_string(layer) + ": the simulated rig has " +
                    std::to_string(options_.layers.layers.size()) + " panels (0.." +
                    std::to_string(options_.layers.layers.size() - 1) + ")");
  const auto& s = options_.layers.layers[layer].sampling;
  return std::unique_ptr<display::Panel>(new SimPanel(shared_from_this(), layer, cv::Size(s.width, s.height)));
}

// ---------------------------------------------------------------------------------------------
// The camera

namespace {

bool sensor_supports(SensorKind sensor, capture::PixelFormat f) {
  if (sensor == SensorKind::kMono) return f == capture::PixelFormat::kMono8 || f == capture::PixelFormat::kMono16;
  return f == capture::PixelFormat::kBayerRG8;
}

const char* sensor_formats(SensorKind sensor) {
  return sensor == SensorKind::kMono ? "Mono8, Mono16 (12-bit values)" : "BayerRG8 (delivered demosaiced)";
}

}  // namespace

class SimCamera final : public capture::Camera {
 public:
  explicit SimCamera(std::shared_ptr<SimRig> rig) : rig_(std::move(rig)) {}

  Status configure(const capture::CameraSettings& s) override {
    const SimOptions& o = rig_->options();
    CameraState& cam = rig_->impl_->camera;
    // Validate everything before changing anything.
    if (s.exposure_us && (!std::isfinite(*s.exposure_us) || *s.exposure_us < 10.0 || *s.exposure_us > 2e6))
      return InvalidArgument("sim camera: ExposureTime must be 10 .. 2000000 us, got " + std::to_string(*s.exposure_us));
    if (s.gain_db && (!std::isfinite(*s.gain_db) || *s.gain_db < 0.0 || *s.gain_db > 24.0))
      return InvalidArgument("sim camera: Gain must be 0 .. 24 dB, got " + std::to_string(*s.gain_db));
    if (s.pixel_format && !sensor_supports(o.sensor, *s.pixel_format))
      return Unsupported("sim camera: PixelFormat " + std::string(capture::pixel_format_name(*s.pixel_format)) +
                         " is not offered by this sensor; it offers " + sensor_formats(o.sensor));
    const cv::Rect full(0, 0, o.sensor_width_px, o.sensor_height_px);
    if (s.region) {
      const cv::Rect r = *s.region;
      if (r.width <= 0 || r.height <= 0 || (r & full) != r)
        return InvalidArgument("sim camera: region " + std::to_string(r.x) + "," + std::to_string(r.y) + " " +
                               std::to_string(r.width) + "x" + std::to_string(r.height) + " does not lie inside the " +
                               std::to_string(full.width) + "x" + std::to_string(full.height) + " sensor");
      if (o.sensor == SensorKind::kBayerRggb && (r.x % 2 || r.y % 2 || r.width % 2 || r.height % 2))
        return InvalidArgument("sim camera: a Bayer sensor's region needs even offsets and sizes, got " +
                               std::to_string(r.x) + "," + std::to_string(r.y) + " " + std::to_string(r.width) + "x" +
                               std::to_string(r.height));
    }
    if (s.focus_d && (!std::isfinite(*s.focus_d) || *s.focus_d < 0.0 || *s.focus_d > 10.0))
      return InvalidArgument("sim camera: focus_d must be 0 .. 10 diopters (the lens focuses from infinity to 0.1 m), got " +
                             std::to_string(*s.focus_d));
    if (s.trigger == capture::TriggerMode::kSoftware && s.trigger_source != "Software")
      return InvalidArgument("sim camera: TriggerSource must be 'Software' for a software trigger, got '" +
                             s.trigger_source + "'");
    if (s.trigger == capture::TriggerMode::kHardware && s.trigger_source != "Line0")
      return InvalidArgument("sim camera: TriggerSource must be 'Line0' (the firmware's frame sync) for a hardware "
                             "trigger, got '" + s.trigger_source + "'");
    if (s.buffer_count < 1 || s.buffer_count > 256)
      return InvalidArgument("sim camera: buffer_count must be 1 .. 256, got " + std::to_string(s.buffer_count));

    std::lock_guard lock(cam.mutex);
    if (cam.started && ((s.pixel_format && *s.pixel_format != cam.format) || (s.region && *s.region != cam.region) ||
                        s.trigger != cam.trigger || s.buffer_count != cam.buffer_count))
      return FailedPrecondition("sim camera: PixelFormat, region, trigger and buffers cannot change while acquiring; stop first");
    if (s.exposure_us) cam.exposure_us = *s.exposure_us;
    if (s.gain_db) cam.gain_db = *s.gain_db;
    if (s.pixel_format) cam.format = *s.pixel_format;
    if (s.region) cam.region = *s.region;
    if (s.focus_d) cam.focus_d = *s.focus_d;
    cam.trigger = s.trigger;
    cam.trigger_source = s.trigger_source;
    cam.buffer_count = s.buffer_count;
    return Status::Ok();
  }

  capture::CameraInfo info() const override {
    const SimOptions& o = rig_->options();
    CameraState& cam = rig_->impl_->camera;
    std::lock_guard lock(cam.mutex);
    capture::CameraInfo i;
    i.uri = "sim:";
    i.model = std::string("fro-sim 12 mm f/2.8, 1/2\" ") + (o.sensor == SensorKind::kMono ? "mono" : "RGGB Bayer") + " " +
              std::to_string(o.sensor_width_px) + "x" + std::to_string(o.sensor_height_px);
    i.width = cam.region.width;
    i.height = cam.region.height;
    i.pixel_format = cam.format;
    i.exposure_us = cam.exposure_us;
    i.gain_db = cam.gain_db;
    i.bits_per_sample = internal::bits_per_sample(cam.format);
    return i;
  }

  Status start() override {
    CameraState& cam = rig_->impl_->camera;
    std::lock_guard lock(cam.mutex);
    if (cam.started) return FailedPrecondition("sim camera: already acquiring");
    cam.started = true;
    cam.pending_triggers = 0;
    return Status::Ok();
  }

  Status trigger() override {
    CameraState& cam = rig_->impl_->camera;
    std::lock_guard lock(cam.mutex);
    if (cam.trigger != capture::TriggerMode::kSoftware)
      return Unsupported("sim camera: trigger() needs TriggerMode software");
    if (!cam.started) return FailedPrecondition("sim camera: trigger() before start()");
    ++cam.pending_triggers;
    cam.triggered.notify_all();
    return Status::Ok();
  }

  Result<capture::Frame> grab(std::chrono::milliseconds timeout) override {
    CameraState& cam = rig_->impl_->camera;
    internal::ExposureSettings exposure;
    cv::Rect region;
    double focus = 0;
    uint64_t frame_id = 0;
    {
      std::unique_lock lock(cam.mutex);
      if (!cam.started) return FailedPrecondition("sim camera: grab() before start()");
      if (cam.trigger != capture::TriggerMode::kFreeRun) {
        if (!cam.triggered.wait_for(lock, timeout, [&] { return cam.pending_triggers > 0 || !cam.started; })) {
          ++cam.stats.timeouts;
          return Timeout("sim camera: no frame within " + std::to_string(timeout.count()) + " ms (waiting for a " +
                         (cam.trigger == capture::TriggerMode::kSoftware ? "software" : "hardware") + " trigger)");
        }
        if (!cam.started) return Cancelled("sim camera: stopped while waiting for a trigger");
        --cam.pending_triggers;
      }
      frame_id = cam.next_frame_id++;
      exposure.exposure_us = cam.exposure_us;
      exposure.gain_db = cam.gain_db;
      exposure.format = cam.format;
      exposure.region_origin = cam.region.tl();
      region = cam.region;
      focus = cam.focus_d;
    }
    const SimOptions& o = rig_->options();
    const SimTruth& truth = rig_->truth();
    ViewState view{rig_->stage_angle_deg() + truth.camera.stage_angle_offset_deg, focus};
    FRO_ASSIGN_OR_RETURN(cv::Mat nits, rig_->render_luminance(view, region));
    capture::Frame frame;
    frame.image = internal::expose(nits, truth.camera, exposure, o.sensor, o.seed, frame_id);
    frame.frame_id = frame_id;
    frame.source_format = exposure.format;
    // The simulated device clock: frames follow each other at the frame period (or the exposure, if
    // longer), so timestamps are deterministic.
    const double period_ns = std::max(1e9 / o.frame_rate_hz, exposure.exposure_us * 1e3);
    frame.timestamp_ns = static_cast<int64_t>(std::llround(period_ns * static_cast<double>(frame_id)));
    std::lock_guard lock(cam.mutex);
    ++cam.stats.frames;
    return frame;
  }

  Status stop() override {
    CameraState& cam = rig_->impl_->camera;
    std::lock_guard lock(cam.mutex);
    cam.started = false;
    cam.pending_triggers = 0;
    cam.triggered.notify_all();
    return Status::Ok();
  }

  capture::CaptureStats stats() const override {
    CameraState& cam = rig_->impl_->camera;
    std::lock_guard lock(cam.mutex);
    return cam.stats;
  }

 private:
  std::shared_ptr<SimRig> rig_;
};

std::unique_ptr<capture::Camera> SimRig::camera() { return std::make_unique<SimCamera>(shared_from_this()); }

void add_backends(std::shared_ptr<SimRig> rig, capture::CameraRegistry& cameras, display::PanelRegistry& panels) {
  cameras.add("sim", [rig](const std::string& rest) -> Result<std::unique_ptr<capture::Camera>> {
    if (!rest.empty()) return InvalidArgument("camera URI 'sim:" + rest + "': the simulated rig has one camera, 'sim:'");
    return rig->camera();
  });
  panels.add("sim", [rig](const std::string& rest) -> Result<std::unique_ptr<display::Panel>> {
    char* end = nullptr;
    const long j = std::strtol(rest.c_str(), &end, 10);
    if (rest.empty() || *end != '\0' || j < 0 || j > 1000)
      return InvalidArgument("panel URI 'sim:" + rest + "': expected sim:N, N the layer (0 is the first)");
    return rig->panel(static_cast<int>(j));
  });
}

}  // namespace fro::sim
