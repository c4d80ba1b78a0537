# rig/: assembles a rig from its config (docs/DAEMON.md "The rig config"): every backend by URI
# through the registries, the simulated rig's included. Used by daemon/ and tools/.
fro_module(rig DEPS fro::core fro::optics fro::display fro::capture fro::firmware_host fro::sim fro::calib
  nlohmann_json::nlohmann_json ${OpenCV_LIBS})
