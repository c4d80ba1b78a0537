fro_module(display DEPS fro::core fro::optics ${OpenCV_LIBS} SUBDIRS x11 file)
