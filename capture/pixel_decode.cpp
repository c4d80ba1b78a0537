#include "capture/pixel_decode.h"

#include <cstring>
#include <string>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace fro::capture {
namespace {

// OpenCV names a Bayer pattern by the 2x2 block that starts at the second row and column, so the
// GenICam name (the block at row 0, column 0) maps to its diagonal twin.
int bayer_to_bgr_code(PixelFormat f) {
  switch (f) {
    case PixelFormat::kBayerRG8: return cv::COLOR_BayerBG2BGR;
    case PixelFormat::kBayerGR8: return cv::COLOR_BayerGB2BGR;
    case PixelFormat::kBayerGB8: return cv::COLOR_BayerGR2BGR;
    case PixelFormat::kBayerBG8: return cv::COLOR_BayerRG2BGR;
    default: return -1;
  }
}

}  // namespace

size_t raw_bytes_per_pixel(PixelFormat format) {
  switch (format) {
    case PixelFormat::kMono8:
    case PixelFormat::kBayerRG8:
    case PixelFormat::kBayerGR8:
    case PixelFormat::kBayerGB8:
    case PixelFormat::kBayerBG8: return 1;
    case PixelFormat::kMono16:
    case PixelFormat::kYuyv: return 2;
    case PixelFormat::kRgb8: return 3;
    case PixelFormat::kMjpeg: return 0;
  }
  return 0;
}

Result<cv::Mat> decode_pixels(PixelFormat format, const uint8_t* data, size_t bytes, int width, int height,
                              size_t bytes_per_line) {
  if (width <= 0 || height <= 0)
    return InvalidArgument("decode " + std::string(pixel_format_name(format)) + ": image size " + std::to_string(width) +
                           "x" + std::to_string(height) + " is not positive");
  if (data == nullptr) return InvalidArgument("decode: no data");
  try {
    if (format == PixelFormat::kMjpeg) {
      cv::Mat encoded(1, static_cast<int>(bytes), CV_8UC1, const_cast<uint8_t*>(data));
      cv::Mat image = cv::imdecode(encoded, cv::IMREAD_COLOR);
      if (image.empty()) return ParseError("MJPEG frame of " + std::to_string(bytes) + " bytes does not decode");
      if (image.cols != width || image.rows != height)
        return ParseError("MJPEG frame decodes to " + std::to_string(image.cols) + "x" + std::to_string(image.rows) +
                          ", negotiated " + std::to_string(width) + "x" + std::to_string(height));
      return image;
    }
    const size_t bpp = raw_bytes_per_pixel(format);
    const size_t row = static_cast<size_t>(width) * bpp;
    const size_t stride = bytes_per_line == 0 ? row : bytes_per_line;
    if (stride < row)
      return InvalidArgument("decode " + std::string(pixel_format_name(format)) + ": bytes_per_line " +
                             std::to_string(stride) + " is less than a row of " + std::to_string(row) + " bytes");
    const size_t needed = stride * static_cast<size_t>(height - 1) + row;
    if (bytes < needed)
      return ParseError(std::string(pixel_format_name(format)) + " frame " + std::to_string(width) + "x" +
                        std::to_string(height) + " needs " + std::to_string(needed) + " bytes, got " + std::to_string(bytes));
    void* raw = const_cast<uint8_t*>(data);
    switch (format) {
      case PixelFormat::kMono8: return cv::Mat(height, width, CV_8UC1, raw, stride).clone();
      case PixelFormat::kMono16: {
        // Little-endian on the wire; this project targets x86-64, whose native order it is.
        cv::Mat out(height, width, CV_16UC1);
        for (int y = 0; y < height; ++y) std::memcpy(out.ptr(y), data + stride * y, row);
        return out;
      }
      case PixelFormat::kRgb8: {
        cv::Mat out;
        cv::cvtColor(cv::Mat(height, width, CV_8UC3, raw, stride), out, cv::COLOR_RGB2BGR);
        return out;
      }
      case PixelFormat::kBayerRG8:
      case PixelFormat::kBayerGR8:
      case PixelFormat::kBayerGB8:
      case PixelFormat::kBayerBG8: {
        cv::Mat out;
        cv::demosaicing(cv::Mat(height, width, CV_8UC1, raw, stride), out, bayer_to_bgr_code(format));
        return out;
      }
      case PixelFormat::kYuyv: {
        if (width % 2 != 0) return ParseError("YUYV frame width " + std::to_string(width) + " is odd");
        cv::Mat out;
        cv::cvtColor(cv::Mat(height, width, CV_8UC2, raw, stride), out, cv::COLOR_YUV2BGR_YUYV);
        return out;
      }
      case PixelFormat::kMjpeg: break;
    }
  } catch (const cv::Exception& e) {
    return InternalError("decode " + std::string(pixel_format_name(format)) + ": OpenCV: " + e.what());
  }
  return InternalError("decode: unhandled pixel format");
}

}  // namespace fro::capture
