# capture/: the camera interface (camera.h) and its hardware backends, Aravis (GigE/USB3 Vision) and
# V4L2 (raw ioctls). The simulated camera lives in sim/.
fro_module(capture DEPS fro::core ${OpenCV_LIBS} PRIVATE_DEPS PkgConfig::ARAVIS SUBDIRS aravis v4l2)
