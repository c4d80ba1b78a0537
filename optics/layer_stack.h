// The display: planar layers at depths (diopters), each sampled as an ImageSampling. The layers of
// the paper's system 2 stand at 1.0 D and 0.4 D, 700 x 350 pixels over 38 x 19 degrees.
#pragma once

#include <string>
#include <vector>

#include "core/status.h"
#include "optics/sampling.h"
#include "optics/viewer.h"

namespace fro::optics {

enum class LayerBlend { kAdditive, kAttenuating };

struct Layer {
  double depth_d = 1.0;
  ImageSampling sampling{700, 350, 38.0, 19.0};
};

struct LayerStack {
  std::vector<Layer> layers;  // in rig order: layer 0 is panel 0
  LayerBlend blend = LayerBlend::kAdditive;

  // The paper's system 2: 1.0 D and 0.4 D, 700 x 350 over 38 x 19 deg.
  static LayerStack paper_system2();
  // Same sampling at the given depths.
  static LayerStack with_depths(const std::vector<double>& depths_d, ImageSampling sampling = {700, 350, 38.0, 19.0});
};

// Depths must be finite and >= 0 (0 is infinity), at least one layer, valid sampling.
Status validate(const LayerStack& stack);

// Continuous pixel coordinates (col, row) where a ray meets layer j; false if it never reaches the
// plane. Coordinates may fall outside the image: the caller decides what outside means.
struct PixelCoord {
  double col, row;
};
bool hit_layer_pixel(const Ray& ray, const Layer& layer, PixelCoord* out);

}  // namespace fro::optics
