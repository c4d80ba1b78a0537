// Scenes: what the viewer should see. Textured planes with alpha (front-most opaque hit wins,
// composited front to back), or an RGB-D pair, which is loaded as a stack of depth slices (each a
// textured plane; see docs/SOLVER.md). Colours are linear light in [0, 1].
//
// JSON (paths relative to the scene file; unknown keys are refused):
//   {"planes":[{"image":"a.png","depth_d":1.0,"fov_deg":[38,19]}]}          fov_deg optional
//   {"rgbd":{"color":"c.png","depth":"d.png","depth_scale_d":0.001,"fov_deg":[38,19],"slices":32}}
// depth_scale_d: diopters per depth-PNG unit; fov_deg and slices optional.
#pragma once

#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "core/status.h"

namespace fro::solver {

struct ScenePlane {
  cv::Mat color;        // CV_32FC1 (grey) or CV_32FC3 (BGR), linear light in [0, 1]
  cv::Mat alpha;        // CV_32FC1 in [0, 1], same size as color; empty = opaque
  double depth_d = 1.0; // diopters, >= 0 (0 is infinity)
  // Angular extent seen from the resting pupil centre (tangent-sampled like a layer). Absent: the
  // rig's field of view (the first layer's).
  std::optional<std::pair<double, double>> fov_deg;
};

struct Scene {
  std::vector<ScenePlane> planes;
  std::string source;  // the file it came from, for messages; empty when built in code

  // 1 when every plane is grey (one channel, or three equal channels), else 3. A grey scene is
  // solved once.
  int channels() const;
  // Distinct plane depths, ascending.
  std::vector<double> depths_d() const;

  // One opaque picture floated at depth_d (the paper's Fig. 4 case). `rgb_or_rgba_linear`:
  // CV_32FC1, CV_32FC3 or CV_32FC4 (BGRA; alpha taken from channel 3), or the 8-bit equivalents,
  // which are taken as display-encoded (gamma 2.2) and decoded to linear.
  static Scene single_plane(cv::Mat rgb_or_rgba_linear, double depth_d,
                            std::optional<std::pair<double, double>> fov_deg = std::nullopt);
  // An RGB-D pair in code: colour (as single_plane), depth in diopters (CV_32FC1, same size),
  // sliced into `slices` planes between the nearest and farthest depth.
  static Result<Scene> from_rgbd(cv::Mat color, const cv::Mat& depth_d, std::optional<std::pair<double, double>> fov_deg,
                                 int slices = 32);
};

// Refuses empty scenes, wrong image types, mismatched colour/alpha sizes, NaN/negative depths,
// colours outside [0, 1] (after conversion) and bad fields of view; names the plane.
Status validate(const Scene& scene);

namespace detail {
// The lowest and highest value of a CV_32F image (any channel count) and whether every value is
// finite, in one vectorised pass (validate() and the stream's change tracking run it every frame).
struct ValueRange {
  float lo = 0, hi = 0;
  bool finite = true;
};
ValueRange value_range(const cv::Mat& image);
}  // namespace detail

// Reads a scene file. Errors name the file and the field: "s.json: planes[0].depth_d: is NaN".
Result<Scene> load_scene(const std::string& json_path);
// The same from parsed JSON; `base_dir` resolves image paths; `what` names the source.
Result<Scene> parse_scene(const nlohmann::json& json, const std::string& base_dir, const std::string& what);

// Image I/O shared by the commands: PNG (8- or 16-bit) to linear float (gamma 2.2 decode, alpha
// kept separately) and back. The display encoding is a pure power law, gamma 2.2 (sRGB-like, not
// the piecewise sRGB curve).
inline constexpr double kDisplayGamma = 2.2;
struct LinearImage {
  cv::Mat color;  // CV_32FC1 or CV_32FC3
  cv::Mat alpha;  // CV_32FC1 or empty
};
// `linear_encoded`: the file holds linear values (our layer_<j>_linear.png), no gamma decode.
Result<LinearImage> read_png_linear(const std::string& path, bool linear_encoded = false);
// The same from bytes in memory (`what` names them in messages).
Result<LinearImage> decode_png_linear(const std::string& bytes, const std::string& what, bool linear_encoded = false);
// 8-bit display-encoded (gamma 2.2) PNG of a linear image, written atomically.
Status write_png_display(const std::string& path, const cv::Mat& linear);
// 16-bit linear PNG, written atomically.
Status write_png_linear16(const std::string& path, const cv::Mat& linear);

}  // namespace fro::solver
