// Raw device buffers to the cv::Mat images of capture/camera.h, shared by every backend.
#pragma once

#include <cstddef>
#include <cstdint>

#include <opencv2/core.hpp>

#include "capture/camera.h"

namespace fro::capture {

// Decodes one raw frame:
//   Mono8 -> CV_8UC1, Mono16 (little-endian, as GigE Vision and V4L2 Y16 send it) -> CV_16UC1,
//   RGB8 -> CV_8UC3 BGR, Bayer*8 -> demosaiced CV_8UC3 BGR, YUYV -> CV_8UC3 BGR,
//   MJPEG -> CV_8UC3 BGR (bytes = the compressed size).
// `bytes_per_line` 0 means tightly packed. Returns a copy, so the device buffer can be requeued at once.
// A buffer shorter than the image needs, or a JPEG that does not decode, is a Parse error.
Result<cv::Mat> decode_pixels(PixelFormat format, const uint8_t* data, size_t bytes, int width, int height,
                              size_t bytes_per_line = 0);

// Bytes per pixel of the raw, uncompressed format (2 for YUYV, 0 for MJPEG).
size_t raw_bytes_per_pixel(PixelFormat format);

}  // namespace fro::capture
