// Procedural scenes for the benchmarks and the adaptive-mode measurements (issue 4): nothing is
// downloaded, every scene is a pure function of its parameters and seed, so runs are repeatable.
//
//   single_plane        a full-field textured picture at one depth
//   object_on_black     a textured disk covering `coverage` of the field, transparent elsewhere
//   full_field_rgbd     a full-field RGB-D scene: a tilted ground from far to near plus a bump
//   small_change        a sequence: a static full-field picture where only a small square changes
//   moving_object       a sequence: a textured object sliding across a far background (realtime)
//
// Textures mix several spatial frequencies up to about the layers' Nyquist limit (9 cpd for
// 700 px over 38 deg), so that focus errors and resolution loss both show in the metrics.
#pragma once

#include <string>
#include <utility>
#include <vector>

#include <opencv2/core.hpp>

#include "core/status.h"
#include "solver/scene.h"

namespace fro::solver::baseline {

struct SceneGeometry {
  int width = 700, height = 350;                  // texture pixels
  std::pair<double, double> fov_deg{38.0, 19.0};  // the rig's field of view
  bool grey = false;                              // one channel instead of BGR
  unsigned seed = 1;
};

// A BGR (or grey) CV_32F texture in [0.05, 0.95]: sinusoids of 0.5..8 cpd at random phases plus
// a few sharp-edged blobs. `phase` shifts it (for sequences).
cv::Mat procedural_texture(const SceneGeometry& g, double phase = 0.0);

Scene single_plane(const SceneGeometry& g, double depth_d);
// A disk covering `coverage` (0, 1] of the field's area, centred at (cx, cy) in [0, 1] image units.
Result<Scene> object_on_black(const SceneGeometry& g, double depth_d, double coverage, double cx = 0.5, double cy = 0.5);
// Depth from far_d at the top to near_d at the bottom, with a bump toward near_d in the middle.
Result<Scene> full_field_rgbd(const SceneGeometry& g, double far_d, double near_d, int slices = 16);

// A sequence of `frames` scenes: the same picture at depth_d, with a square of `region_fraction`
// of the field's area (at the centre) re-textured each frame.
Result<std::vector<Scene>> small_change_sequence(const SceneGeometry& g, double depth_d, double region_fraction, int frames);
// A sequence: an object (disk of `coverage`) at near_d moving left to right by `step_deg` per
// frame over a textured background at far_d.
Result<std::vector<Scene>> moving_object_sequence(const SceneGeometry& g, double near_d, double far_d, double coverage,
                                                  double step_deg, int frames);

}  // namespace fro::solver::baseline
