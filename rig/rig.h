// Assembles a rig from its config: every backend is opened by its URI through the registries
// (capture::CameraRegistry, display::PanelRegistry, firmware::DeviceRegistry) with the hardware
// backends and, when any URI is "sim:", the simulated rig's. tools/ and daemon/ use it; it is the
// one place besides tests that knows sim/ exists.
#pragma once

#include <atomic>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "calib/rig_io.h"
#include "capture/camera.h"
#include "core/calibration_file.h"
#include "core/status.h"
#include "display/output_pipeline.h"
#include "display/panel_group.h"
#include "firmware-host/rig_device.h"
#include "rig/config.h"

namespace fro::sim {
class SimRig;
class SimFirmware;
}  // namespace fro::sim

namespace fro::rig {

// A camera whose cable can be pulled: wraps any camera and answers Disconnected while unplugged.
// The rig puts it in front of the simulated camera so that tests and the daemon's sim-only fault
// command can make the camera vanish and return (sim/ injects faults on the firmware side only).
class UnpluggableCamera final : public capture::Camera {
 public:
  explicit UnpluggableCamera(std::unique_ptr<capture::Camera> inner) : inner_(std::move(inner)) {}
  void set_plugged(bool plugged) { plugged_.store(plugged); }
  bool plugged() const { return plugged_.load(); }

  Status configure(const capture::CameraSettings& settings) override;
  capture::CameraInfo info() const override { return inner_->info(); }
  Status start() override;
  Status trigger() override;
  Result<capture::Frame> grab(std::chrono::milliseconds timeout) override;
  Status stop() override;
  capture::CaptureStats stats() const override { return inner_->stats(); }

 private:
  Status check() const;
  std::unique_ptr<capture::Camera> inner_;
  std::atomic<bool> plugged_{true};
};

class Rig {
 public:
  // Opens every backend; fails naming the first that cannot be opened. A stage is homed when the
  // config says so.
  static Result<std::unique_ptr<Rig>> open(const RigConfig& config);
  ~Rig();

  const RigConfig& config() const { return config_; }
  display::PanelGroup& panels() { return *panels_; }
  capture::Camera& camera() { return *camera_; }
  bool has_stage() const { return stage_ != nullptr; }
  firmware::RigDevice* stage() { return stage_.get(); }

  // What the calibrations need (calib/rig_io.h), bound to this rig's backends.
  calib::RigIo rig_io();
  // Output pipeline options from the config's panels (sizes, mirrors), identity alignment.
  display::OutputPipelineOptions output_options() const;

  // Reopens the camera or the stage through its registry after it went away.
  Status reopen_camera();
  Status reopen_stage();

  // The simulated rig behind "sim:" URIs (null when there is none). Reports and tests may read its
  // truth; the daemon's control code never does.
  std::shared_ptr<sim::SimRig> sim() const { return sim_; }
  std::shared_ptr<sim::SimFirmware> sim_firmware() const { return sim_firmware_; }
  // The sim camera's cable (null unless the camera is the simulated one).
  UnpluggableCamera* sim_camera_cable() { return camera_cable_; }

  // A description for status replies: id, layers, backend URIs.
  nlohmann::json describe() const;

 private:
  Rig() = default;
  Status open_backends();

  RigConfig config_;
  std::shared_ptr<sim::SimRig> sim_;
  std::shared_ptr<sim::SimFirmware> sim_firmware_;
  capture::CameraRegistry cameras_;
  display::PanelRegistry panel_registry_;
  firmware::DeviceRegistry devices_;
  std::optional<display::PanelGroup> panels_;
  std::unique_ptr<capture::Camera> camera_;
  UnpluggableCamera* camera_cable_ = nullptr;
  std::unique_ptr<firmware::RigDevice> stage_;
};

}  // namespace fro::rig
