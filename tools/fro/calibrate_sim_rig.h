// Binds calib::RigIo to a simulated rig: its panels, its camera and its stage. Used by
// `fro calibrate ... --rig sim[:...]` and by tests/calib (calib/ itself never sees sim/).
#pragma once

#include <memory>
#include <vector>

#include "calib/rig_io.h"
#include "sim/rig.h"

namespace fro::calib {

struct SimRigBinding {
  std::shared_ptr<sim::SimRig> rig;
  std::vector<std::unique_ptr<display::Panel>> panels;
  std::unique_ptr<capture::Camera> camera;
  RigIo io;
};

inline Result<std::unique_ptr<SimRigBinding>> bind_sim_rig(const sim::SimOptions& options, std::string rig_id) {
  auto b = std::make_unique<SimRigBinding>();
  FRO_ASSIGN_OR_RETURN(b->rig, sim::SimRig::create(options));
  for (size_t j = 0; j < options.layers.layers.size(); ++j) {
    FRO_ASSIGN_OR_RETURN(auto panel, b->rig->panel(static_cast<int>(j)));
    b->io.panels.push_back(panel.get());
    b->panels.push_back(std::move(panel));
    display::PanelOutputConfig out;
    out.size = {options.layers.layers[j].sampling.width, options.layers.layers[j].sampling.height};
    out.mirror_x = j < options.mirror_x.size() && options.mirror_x[j];
    b->io.output.panels.push_back(out);
  }
  b->io.output.transfer = options.panel_transfer;
  b->io.output.threads = 1;
  b->camera = b->rig->camera();
  b->io.camera = b->camera.get();
  std::weak_ptr<sim::SimRig> weak = b->rig;
  b->io.move_stage_to = [weak](double deg) -> Status {
    auto rig = weak.lock();
    if (!rig) return FailedPrecondition("the simulated rig is gone");
    rig->set_stage_angle_deg(deg);
    return Status::Ok();
  };
  b->io.layers = options.layers;
  b->io.camera_sampling = options.sensor_sampling();
  b->io.nominal_axis_distance_mm = options.nominal_camera().axis_distance_m * 1000.0;
  b->io.camera_settings.pixel_format = options.sensor == sim::SensorKind::kMono ? capture::PixelFormat::kMono16
                                                                                : capture::PixelFormat::kBayerRG8;
  b->io.camera_settings.exposure_us = 20000.0;
  b->io.rig_id = std::move(rig_id);
  return b;
}

}  // namespace fro::calib
