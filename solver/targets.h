// Internal: target rendering over a list of retinal pixels, and layer packing, shared by render.cpp,
// solve.cpp and metrics.cpp.
#pragma once

#include <cstdint>
#include <utility>
#include <vector>

#include <opencv2/core.hpp>

#include "core/status.h"
#include "optics/layer_stack.h"
#include "solver/forward_model.h"
#include "solver/scene.h"

namespace fro::solver::detail {

// A scene's planes front to back (the nearest first; equal depths keep file order), each split into
// `channels` planar channels: prepared once for the renders of many views (splitting and copying
// every plane for each view had cost half of the offline case's target render).
struct PreparedPlane {
  optics::ImageSampling sampling;
  double depth_d = 0;
  std::vector<std::vector<float>> color;  // planar channels
  std::vector<float> alpha;               // empty: opaque inside the extent
};
struct PreparedScene {
  std::vector<PreparedPlane> planes;
  int channels = 1;
};
// channels 1 takes the mean of a colour scene's channels (only used for grey scenes).
PreparedScene prepare_scene(const Scene& scene, std::pair<double, double> default_fov, int channels);

// Renders the scene for `view` at the given retinal pixels: out[c * pixels.size() + i] for channel
// c in [0, channels).
void render_scene_pixels(const PreparedScene& scene, const View& view, const optics::ImageSampling& retina,
                         const std::vector<std::int32_t>& pixels, float* out);
// The whole retinal image of a prepared scene for `view` (CV_32FC1 or CV_32FC3), as render_target.
cv::Mat render_target_image(const PreparedScene& scene, const View& view, const optics::ImageSampling& retina);

// The same targets for every view at once, with the fast model's structure instead of traced rays:
// each scene plane, front to back, is blurred per focus and warped per gaze along the chief ray
// (the fast forward model of a one-layer stack at the plane's depth), and the planes are
// composited over each other with their blurred alpha. Occlusion edges are approximate (the alpha
// is blurred before compositing, not per ray); planes without content are skipped. `targets`
// receives targets[c * rows + v * R + r] with R = pixels.size() (or the retina's pixel count when
// `pixels` is empty) and rows = R * views.size().
Status render_scene_targets_fast(const Scene& scene, std::pair<double, double> default_fov, const std::vector<View>& views,
                                 const optics::ImageSampling& retina, const std::vector<std::int32_t>& pixels, int channels,
                                 std::vector<float>& targets);

// One channel of each layer image, packed one layer after another (the model's x).
Status check_layers(const std::vector<cv::Mat>& layers, const optics::LayerStack& stack, const char* what);
void pack_channel(const std::vector<cv::Mat>& layers, int channel, const optics::LayerStack& stack, float* x);
// Writes channel `channel` of x into layer images (allocated by the caller with the right type).
void unpack_channel(const float* x, int channel, const optics::LayerStack& stack, std::vector<cv::Mat>& layers);

// The rig's field of view (the first layer's), which planes without fov_deg span.
inline std::pair<double, double> rig_fov(const optics::LayerStack& stack) {
  return {stack.layers.front().sampling.fov_x_deg, stack.layers.front().sampling.fov_y_deg};
}

}  // namespace fro::solver::detail
