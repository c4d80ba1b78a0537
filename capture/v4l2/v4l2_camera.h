// UVC and other V4L2 capture devices through raw ioctls (<linux/videodev2.h>) and mmap streaming:
// plain open/ioctl/mmap, no libv4l2 (which would also bypass umockdev in the tests).
//
// URI rest: the device node, "/dev/video0". Formats: YUYV, MJPEG (decoded to BGR), GREY (Mono8),
// Y16 (Mono16), RGB24 (RGB8) and the 8-bit Bayer fourccs. The device's negotiated format, size,
// bytes per line and frame interval are reported in CameraInfo.
#pragma once

#include <cstdint>
#include <memory>
#include <string>

#include "capture/camera.h"

namespace fro::capture {

Result<std::unique_ptr<Camera>> open_v4l2_camera(const std::string& device_path);

// "YUYV" for V4L2_PIX_FMT_YUYV: the four characters of a fourcc, '.' for unprintable ones.
std::string fourcc_name(uint32_t fourcc);

}  // namespace fro::capture
