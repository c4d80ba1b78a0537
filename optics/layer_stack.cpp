#include "optics/layer_stack.h"

#include <cmath>

namespace fro::optics {

LayerStack LayerStack::paper_system2() { return with_depths({1.0, 0.4}); }

LayerStack LayerStack::with_depths(const std::vector<double>& depths_d, ImageSampling sampling) {
  LayerStack s;
  for (double d : depths_d) s.layers.push_back({d, sampling});
  return s;
}

Status validate(const LayerStack& stack) {
  if (stack.layers.empty()) return InvalidArgument("layer stack: needs at least one layer");
  for (size_t j = 0; j < stack.layers.size(); ++j) {
    const std::string name = "layer " + std::to_string(j);
    const double d = stack.layers[j].depth_d;
    if (std::isnan(d)) return InvalidArgument(name + ": depth_d is NaN");
    if (!std::isfinite(d)) return InvalidArgument(name + ": depth_d is infinite (a plane at the pupil)");
    if (d < 0) return InvalidArgument(name + ": depth_d must be >= 0 diopters, got " + std::to_string(d));
    FRO_RETURN_IF_ERROR(validate(stack.layers[j].sampling, name.c_str()));
  }
  return Status::Ok();
}

bool hit_layer_pixel(const Ray& ray, const Layer& layer, PixelCoord* out) {
  Tangent t;
  if (!hit_plane(ray, layer.depth_d, &t)) return false;
  out->col = layer.sampling.col_of_u(t.u);
  out->row = layer.sampling.row_of_v(t.v);
  return true;
}

}  // namespace fro::optics
