# calib/: the rotation-axis calibration (three-step cross marks) and the per-colour alignment fit.
# It talks to the rig only through display::Panel, capture::Camera and a stage callback (rig_io.h),
# so the same code runs at the bench; it never links sim/.
fro_module(calib DEPS fro::core fro::optics fro::display fro::capture fro::firmware_host Ceres::ceres ${OpenCV_LIBS})
