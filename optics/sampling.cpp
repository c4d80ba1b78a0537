#include "optics/sampling.h"

#include <string>

namespace fro::optics {

Status validate(const ImageSampling& s, const char* name) {
  const std::string n(name);
  if (s.width <= 0 || s.height <= 0)
    return InvalidArgument(n + ": resolution must be positive, got " + std::to_string(s.width) + "x" +
                           std::to_string(s.height));
  for (double fov : {s.fov_x_deg, s.fov_y_deg}) {
    if (!std::isfinite(fov) || fov <= 0 || fov >= 180)
      return InvalidArgument(n + ": field of view must be in (0, 180) deg, got " + std::to_string(fov));
  }
  return Status::Ok();
}

}  // namespace fro::optics
