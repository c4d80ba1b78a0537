# The calibration suite: the fits on synthetic measurements, detection on rendered images, and the
# whole procedures against the simulated rig (tests may use sim/; calib/ may not).
fro_test(calib LIBS fro::calib fro::sim fro::display fro::capture fro::core fro::optics ${OpenCV_LIBS})
