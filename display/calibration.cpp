#include "display/calibration.h"

namespace fro::display {

Result<ColorAlignment> alignment_from_calibration(const CalibrationFile& file, size_t layer_count, const std::string& what) {
  if (!file.color)
    return FailedPrecondition(what + ": holds no colour calibration (run the alignment calibration first)");
  const ColorCalibration& color = *file.color;
  if (color.layers.size() != layer_count)
    return InvalidArgument(what + ": color.layers holds " + std::to_string(color.layers.size()) + " layers, the display has " +
                           std::to_string(layer_count));
  ColorAlignment out;
  for (const fro::LayerAlignment& layer : color.layers) {
    LayerAlignment l;
    for (Channel c : kChannels) {
      const fro::ChannelAlignment& in = layer.channels[static_cast<size_t>(c)];  // file order r, g, b = Channel order
      l[c].scale = {in.scale[0], in.scale[1]};
      l[c].offset = {in.offset_px[0], in.offset_px[1]};
    }
    out.layers.push_back(l);
  }
  FRO_RETURN_IF_ERROR(validate(out, what + ": color"));
  return out;
}

Result<ColorAlignment> read_alignment(const std::string& calibration_path, size_t layer_count) {
  FRO_ASSIGN_OR_RETURN(CalibrationFile file, read_calibration_file(calibration_path));
  return alignment_from_calibration(file, layer_count, calibration_path);
}

}  // namespace fro::display
