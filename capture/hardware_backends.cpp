// The backends this folder implements, registered explicitly (static libraries drop static initialisers).
#include "capture/aravis/aravis_camera.h"
#include "capture/camera.h"
#include "capture/v4l2/v4l2_camera.h"

namespace fro::capture {

void add_hardware_backends(CameraRegistry& registry) {
  registry.add("aravis", [](const std::string& rest) { return open_aravis_camera(rest); });
  registry.add("v4l2", [](const std::string& rest) { return open_v4l2_camera(rest); });
}

}  // namespace fro::capture
