fro_module(capture DEPS fro::core ${OpenCV_LIBS} SUBDIRS aravis v4l2)
