find_package(X11 REQUIRED)
# X11 only for probing a display before Qt (which aborts on a missing one) touches it.
fro_module(display DEPS fro::core fro::optics ${OpenCV_LIBS} PRIVATE_DEPS X11::X11 OpenMP::OpenMP_CXX SUBDIRS x11 file)
