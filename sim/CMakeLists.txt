# sim/: the simulated rig (panels through optics with known imperfections, the camera on its stage)
# and, in firmware/, the simulated device side of the rig's USB protocol.
fro_module(sim DEPS fro::core fro::optics fro::solver fro::display fro::capture fro::firmware_host
  ${OpenCV_LIBS} OpenMP::OpenMP_CXX nlohmann_json::nlohmann_json SUBDIRS firmware)
