#include "rig/rig.h"

#include "sim/firmware/sim_clock.h"
#include "sim/firmware/sim_firmware.h"
#include "sim/rig.h"

namespace fro::rig {

Status UnpluggableCamera::check() const {
  return plugged_.load() ? Status::Ok() : Disconnected("camera " + inner_->info().uri + ": the device went away");
}
Status UnpluggableCamera::configure(const capture::CameraSettings& settings) {
  FRO_RETURN_IF_ERROR(check());
  return inner_->configure(settings);
}
Status UnpluggableCamera::start() {
  FRO_RETURN_IF_ERROR(check());
  return inner_->start();
}
Status UnpluggableCamera::trigger() {
  FRO_RETURN_IF_ERROR(check());
  return inner_->trigger();
}
Result<capture::Frame> UnpluggableCamera::grab(std::chrono::milliseconds timeout) {
  FRO_RETURN_IF_ERROR(check());
  return inner_->grab(timeout);
}
Status UnpluggableCamera::stop() {
  FRO_RETURN_IF_ERROR(check());
  return inner_->stop();
}

Rig::~Rig() = default;

Result<std::unique_ptr<Rig>> Rig::open(const RigConfig& config) {
  std::unique_ptr<Rig> rig(new Rig());
  rig->config_ = config;
  FRO_RETURN_IF_ERROR(rig->open_backends().with_context("rig '" + config.rig_id + "'"));
  return rig;
}

Status Rig::open_backends() {
  capture::add_hardware_backends(cameras_);
  display::add_hardware_backends(panel_registry_);
  firmware::add_hardware_backends(devices_);

  if (config_.uses_sim()) {
    FRO_ASSIGN_OR_RETURN(sim::SimOptions options, sim::parse_sim_spec("sim:" + config_.sim));
    // The simulated display and camera are the ones the config describes.
    options.layers = config_.layer_stack();
    options.mirror_x.clear();
    for (const auto& l : config_.layers) options.mirror_x.push_back(l.mirror_x);
    options.focal_length_mm = config_.camera.focal_length_mm;
    options.f_number = config_.camera.f_number;
    options.sensor_width_mm = config_.camera.sensor_width_mm;
    options.sensor_height_mm = config_.camera.sensor_height_mm;
    options.sensor_width_px = config_.camera.width_px;
    options.sensor_height_px = config_.camera.height_px;
    FRO_ASSIGN_OR_RETURN(sim_, sim::SimRig::create(options));
    sim::add_backends(sim_, cameras_, panel_registry_);

    sim::SimFirmwareOptions fw;
    fw.seed = options.seed;
    fw.layer_count = static_cast<int>(config_.layers.size());
    // The daemon runs the stage in real time (optionally sped up): a move takes as long as the
    // simulated mechanics say, so progress and cancellation behave as at the bench.
    fw.clock = std::make_shared<sim::RealTimeClock>(config_.sim_stage_speedup);
    FRO_ASSIGN_OR_RETURN(sim_firmware_, sim::SimFirmware::create(fw));
    sim::add_firmware_backend(devices_, sim_firmware_);
    std::weak_ptr<sim::SimFirmware> weak = sim_firmware_;
    sim_->set_stage_angle_source([weak] {
      auto f = weak.lock();
      return f ? f->true_mechanical_angle_deg() : 0.0;
    });
  }

  std::vector<std::string> uris;
  for (const auto& l : config_.layers) uris.push_back(l.panel);
  display::PanelGroupOptions group;
  group.frame_rate_hz = config_.stream.fps;
  FRO_ASSIGN_OR_RETURN(display::PanelGroup panels, display::PanelGroup::open(panel_registry_, uris, group));
  panels_.emplace(std::move(panels));

  FRO_RETURN_IF_ERROR(reopen_camera());
  if (!config_.stage.uri.empty()) {
    FRO_RETURN_IF_ERROR(reopen_stage());
    if (config_.stage.home_on_open) {
      Result<firmware::MoveReport> homed = stage_->home();
      if (!homed.ok()) return homed.status().with_context("stage " + config_.stage.uri + ": homing");
    }
  }
  return Status::Ok();
}

Status Rig::reopen_camera() {
  const bool was_unplugged = camera_cable_ && !camera_cable_->plugged();
  if (was_unplugged) return Disconnected("camera " + config_.camera.uri + ": still unplugged");
  camera_cable_ = nullptr;
  camera_.reset();
  Result<std::unique_ptr<capture::Camera>> cam = cameras_.open(config_.camera.uri);
  if (!cam.ok()) return cam.status().with_context("camera");
  if (config_.camera.uri.rfind("sim:", 0) == 0) {
    auto cable = std::make_unique<UnpluggableCamera>(std::move(*cam));
    camera_cable_ = cable.get();
    camera_ = std::move(cable);
  } else {
    camera_ = std::move(*cam);
  }
  return Status::Ok();
}

Status Rig::reopen_stage() {
  firmware::RigDeviceOptions options;
  if (sim_firmware_ && config_.stage.uri.rfind("sim:", 0) == 0) options = sim::sim_device_options(sim_firmware_);
  if (stage_) return stage_->reconnect().with_context("stage " + config_.stage.uri);
  Result<std::unique_ptr<firmware::RigDevice>> dev = devices_.open(config_.stage.uri, options);
  if (!dev.ok()) return dev.status().with_context("stage");
  stage_ = std::move(*dev);
  return Status::Ok();
}

display::OutputPipelineOptions Rig::output_options() const {
  display::OutputPipelineOptions o;
  for (const auto& l : config_.layers) {
    display::PanelOutputConfig p;
    p.size = {l.width_px, l.height_px};
    p.mirror_x = l.mirror_x;
    p.mirror_y = l.mirror_y;
    o.panels.push_back(p);
  }
  return o;
}

calib::RigIo Rig::rig_io() {
  calib::RigIo io;
  io.rig_id = config_.rig_id;
  for (size_t i = 0; i < panels_->size(); ++i) io.panels.push_back(&panels_->panel(i));
  io.camera = camera_.get();
  firmware::RigDevice* stage = stage_.get();
  io.move_stage_to = [stage](double deg) -> Status {
    if (!stage) return FailedPrecondition("the rig has no stage");
    Result<firmware::MoveReport> r = stage->move_to(deg);
    return r.ok() ? Status::Ok() : r.status();
  };
  io.layers = config_.layer_stack();
  io.camera_sampling = config_.camera_sampling();
  io.nominal_axis_distance_mm = config_.camera.axis_mm;
  io.output = output_options();
  // The whole sensor, stated: a camera keeps its region between sessions (an unset region means
  // "leave it"), so without this a calibration or sweep after the axis calibration would see only
  // that calibration's central window, and the colour calibration would miss most of its dots.
  io.camera_settings.region = cv::Rect(0, 0, config_.camera.width_px, config_.camera.height_px);
  if (config_.camera.exposure_us > 0) io.camera_settings.exposure_us = config_.camera.exposure_us;
  if (config_.camera.gain_db > 0) io.camera_settings.gain_db = config_.camera.gain_db;
  if (!config_.camera.pixel_format.empty()) {
    Result<capture::PixelFormat> f = capture::parse_pixel_format(config_.camera.pixel_format);
    if (f.ok()) io.camera_settings.pixel_format = *f;
  }
  return io;
}

nlohmann::json Rig::describe() const {
  nlohmann::json layers = nlohmann::json::array();
  for (const auto& l : config_.layers) layers.push_back({{"depth_d", l.depth_d}, {"panel", l.panel}, {"res", {l.width_px, l.height_px}}});
  nlohmann::json j = {{"rig_id", config_.rig_id},
                      {"config", config_.source},
                      {"layers", layers},
                      {"camera", config_.camera.uri},
                      {"camera_plugged", camera_cable_ ? camera_cable_->plugged() : true},
                      {"stage", config_.stage.uri},
                      {"calibration_file", config_.calibration_file},
                      {"simulated", sim_ != nullptr}};
  return j;
}

}  // namespace fro::rig
