// Retinal images: the perceived image of layers, and the target image of a scene, for one eye state
// (gaze, focus), with the rays of optics.md (pupil samples toward the conjugate point, bilinear taps).
#pragma once

#include <vector>

#include <opencv2/core.hpp>

#include "core/status.h"
#include "optics/layer_stack.h"
#include "optics/viewer.h"
#include "solver/forward_model.h"
#include "solver/scene.h"

namespace fro::solver {

// The perceived retinal image of additive layers (linear, CV_32FC1 or CV_32FC3 like the layers; each
// layer must match its sampling in the stack). Pixels whose rays miss every layer are 0.
Result<cv::Mat> render_retina(const std::vector<cv::Mat>& layers, const optics::LayerStack& stack,
                              const optics::ViewerModel& eye, const optics::Gaze& gaze, double focus_d,
                              const optics::ImageSampling& retina, int pupil_samples);

// The target retinal image r_T of a scene: each ray takes the planes front to back (alpha
// compositing; the front-most opaque hit wins), black behind. `default_fov_deg` spans planes that
// name no fov_deg (the rig's field of view). Channels: scene.channels().
Result<cv::Mat> render_target(const Scene& scene, std::pair<double, double> default_fov_deg,
                              const optics::ViewerModel& eye, const optics::Gaze& gaze, double focus_d,
                              const optics::ImageSampling& retina, int pupil_samples);

// The same for an arbitrary view (light-field synthesis pinholes use this).
Result<cv::Mat> render_target_view(const Scene& scene, std::pair<double, double> default_fov_deg, const View& view,
                                   const optics::ImageSampling& retina);

}  // namespace fro::solver
