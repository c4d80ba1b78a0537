#include "capture/frame_ops.h"

#include <string>

namespace fro::capture {
namespace {

std::string describe(const cv::Mat& m) {
  return std::to_string(m.cols) + "x" + std::to_string(m.rows) + "x" + std::to_string(m.channels()) + " (depth " +
         std::to_string(m.depth()) + ")";
}

Status check_linear_type(const cv::Mat& image, const char* what) {
  if (image.empty()) return InvalidArgument(std::string(what) + " is empty");
  if (image.channels() != 1 && image.channels() != 3)
    return InvalidArgument(std::string(what) + " has " + std::to_string(image.channels()) + " channels; 1 or 3 expected");
  return Status::Ok();
}

double full_scale(int depth) { return depth == CV_8U ? 255.0 : depth == CV_16U ? 65535.0 : 1.0; }

}  // namespace

Result<cv::Mat> to_linear_float(const cv::Mat& image) {
  FRO_RETURN_IF_ERROR(check_linear_type(image, "image"));
  const int depth = image.depth();
  if (depth != CV_8U && depth != CV_16U && depth != CV_32F)
    return InvalidArgument("image depth " + std::to_string(depth) + " is not 8-bit, 16-bit or float");
  cv::Mat out;
  image.convertTo(out, CV_MAKETYPE(CV_32F, image.channels()), 1.0 / full_scale(depth));
  return out;
}

Status FrameAverager::add(const cv::Mat& image) {
  FRO_RETURN_IF_ERROR(check_linear_type(image, "frame"));
  if (count_ == 0) {
    const int depth = image.depth();
    if (depth != CV_8U && depth != CV_16U && depth != CV_32F)
      return InvalidArgument("frame depth " + std::to_string(depth) + " is not 8-bit, 16-bit or float");
    type_ = image.type();
    size_ = image.size();
    sum_ = cv::Mat::zeros(size_, CV_MAKETYPE(CV_64F, image.channels()));
    sum_squares_ = sum_.clone();
  } else if (image.type() != type_ || image.size() != size_) {
    return InvalidArgument("frame " + std::to_string(count_) + " is " + describe(image) + ", the first was " +
                           std::to_string(size_.width) + "x" + std::to_string(size_.height) + " of type " + std::to_string(type_));
  }
  cv::Mat f;
  image.convertTo(f, sum_.type());
  sum_ += f;
  sum_squares_ += f.mul(f);
  ++count_;
  return Status::Ok();
}

Result<cv::Mat> FrameAverager::mean() const {
  if (count_ == 0) return FailedPrecondition("mean of no frames");
  cv::Mat out;
  sum_.convertTo(out, CV_MAKETYPE(CV_32F, sum_.channels()), 1.0 / (count_ * full_scale(CV_MAT_DEPTH(type_))));
  return out;
}

Result<cv::Mat> FrameAverager::standard_deviation() const {
  if (count_ == 0) return FailedPrecondition("spread of no frames");
  const double n = count_;
  cv::Mat mean = sum_ / n;
  cv::Mat variance = sum_squares_ / n - mean.mul(mean);
  cv::max(variance, 0.0, variance);  // rounding can leave tiny negatives where every frame agrees
  cv::Mat sd;
  cv::sqrt(variance, sd);
  cv::Mat out;
  sd.convertTo(out, CV_MAKETYPE(CV_32F, sum_.channels()), 1.0 / full_scale(CV_MAT_DEPTH(type_)));
  return out;
}

Status validate(const AverageOptions& o) {
  if (o.count < 1 || o.count > 10000) return InvalidArgument("average count must be in 1..10000, got " + std::to_string(o.count));
  if (o.frame_timeout.count() <= 0)
    return InvalidArgument("average frame_timeout must be > 0 ms, got " + std::to_string(o.frame_timeout.count()));
  if (o.max_timeouts < 0) return InvalidArgument("average max_timeouts must be >= 0, got " + std::to_string(o.max_timeouts));
  return Status::Ok();
}

Result<AverageSummary> capture_average(Camera& camera, const AverageOptions& options) {
  FRO_RETURN_IF_ERROR(validate(options));
  const CaptureStats before = camera.stats();
  FrameAverager averager;
  AverageSummary summary;
  int timeouts = 0;
  while (averager.count() < options.count) {
    if (options.software_trigger) FRO_RETURN_IF_ERROR(camera.trigger());
    Result<Frame> frame = camera.grab(options.frame_timeout);
    if (!frame.ok()) {
      if (frame.status().code() == ErrorCode::kTimeout && timeouts < options.max_timeouts) {
        ++timeouts;
        continue;
      }
      return frame.status().with_context("averaging frame " + std::to_string(averager.count() + 1) + " of " +
                                         std::to_string(options.count));
    }
    FRO_RETURN_IF_ERROR(averager.add(frame->image));
    if (averager.count() == 1) summary.first_timestamp_ns = frame->timestamp_ns;
    summary.last_timestamp_ns = frame->timestamp_ns;
  }
  FRO_ASSIGN_OR_RETURN(summary.mean, averager.mean());
  FRO_ASSIGN_OR_RETURN(summary.standard_deviation, averager.standard_deviation());
  const CaptureStats after = camera.stats();
  summary.frames = averager.count();
  summary.dropped = after.dropped - before.dropped;
  summary.incomplete = after.incomplete - before.incomplete;
  summary.timeouts = after.timeouts - before.timeouts;
  return summary;
}

Result<cv::Mat> subtract_dark(const cv::Mat& image, const cv::Mat& dark) {
  FRO_RETURN_IF_ERROR(check_linear_type(image, "image"));
  FRO_RETURN_IF_ERROR(check_linear_type(dark, "dark frame"));
  if (image.depth() != CV_32F || dark.depth() != CV_32F)
    return InvalidArgument("subtract_dark takes linear float images (to_linear_float); got depths " +
                           std::to_string(image.depth()) + " and " + std::to_string(dark.depth()));
  if (image.size() != dark.size())
    return InvalidArgument("dark frame is " + describe(dark) + ", the image " + describe(image));
  cv::Mat d = dark;
  if (dark.channels() != image.channels()) {
    if (dark.channels() != 1) return InvalidArgument("a 3-channel dark frame cannot be subtracted from a 1-channel image");
    cv::merge(std::vector<cv::Mat>{dark, dark, dark}, d);
  }
  cv::Mat out = image - d;
  cv::max(out, 0.0, out);
  return out;
}

}  // namespace fro::capture
