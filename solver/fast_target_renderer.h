// Internal: the fast targets (detail::render_scene_targets_fast) for a stream of frames of one
// geometry, re-rendering only the retinal tiles whose targets can differ from the previous frame's
// (issue 4, "tiles whose targets are ... when streaming, unchanged are skipped").
//
// How a frame is rendered incrementally:
//   1. Each scene plane is compared with the same plane of the previous frame, pixel by pixel
//      (colour and alpha); a plane that appears or vanishes (alpha all zero) counts as all changed.
//   2. A changed pixel reaches the blurred plane within the largest focus kernel's half size; a
//      retinal tile (tile_size x tile_size pixels of one view) reads the blurred plane through its
//      chief-ray bilinear taps, whose bounding box per plane and gaze is computed once. A tile is
//      re-rendered when that box, grown by the kernel reach, holds a changed pixel.
//   3. The re-rendered tiles' rows of the changed planes are computed by the fast model restricted
//      to those rows (one model per gaze: the views of a gaze share their taps), the other planes'
//      contributions are kept from the previous frame, and those rows are composited again front to
//      back over every plane (occlusion stays right).
// The first frame, a change of plane structure (count, depth, size, field of view, channel layout)
// or of the channel count renders everything, as render_scene_targets_fast does.
//
// Exactness: each row's per-plane values are computed by the same fast-model code whichever rows a
// model keeps, and the compositing is one function for both paths, so an incremental frame equals a
// full render of it bit for bit while every focus kernel is applied by direct sums (at most
// kFastModelMaxDirectTaps non-zeros, true for the benchmark cases). Larger kernels go through
// cv::filter2D's DFT over the whole plane, whose round-off reaches every pixel: rows kept from the
// previous frame then differ from a full render by round-off (about 1e-7).
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "core/status.h"
#include "optics/sampling.h"
#include "solver/forward_model.h"
#include "solver/scene.h"

namespace fro::solver::detail {

// What the targets are rendered for: fixed for the renderer's life.
struct FastTargetGeometry {
  std::pair<double, double> default_fov_deg{38.0, 19.0};  // planes without fov_deg span this (the rig's)
  std::vector<View> views;
  optics::ImageSampling retina;
  std::vector<std::int32_t> pixels;  // kept retinal pixels of every view, ascending; empty: all
  int tile_size = 16;                // retinal pixels per tile side
  // An incremental frame renders a changed plane's rows with a fast model per piece of a family's
  // rows, pieces of at least this many rows (a model's build costs about 0.07 ms).
  std::int64_t min_rows_per_model = 1024;
  // What a frame kept for the next may take (each plane's contribution to every row, and its
  // pixels): a scene that needs more (an RGB-D scene of many slices at a large size) is rendered
  // in full every frame, and the report says so.
  std::uint64_t max_history_bytes = std::uint64_t{1} << 30;
};
Status validate(const FastTargetGeometry& g);

// What one render did.
struct FastTargetReport {
  bool full = true;            // everything rendered
  std::string full_reason;     // why ("first frame", "plane 1's depth changed", ...); empty when incremental
  std::int64_t tiles_total = 0, tiles_rendered = 0;  // (view, tile) pairs holding kept pixels
  std::int64_t rows_total = 0, rows_rendered = 0;    // rows = (view, kept pixel)
  int planes = 0, planes_changed = 0;
  double seconds = 0;
  double tile_fraction() const { return tiles_total > 0 ? static_cast<double>(tiles_rendered) / static_cast<double>(tiles_total) : 0.0; }
  nlohmann::json to_json() const;
};

class FastTargetRenderer {
 public:
  static Result<std::unique_ptr<FastTargetRenderer>> create(FastTargetGeometry geometry);
  ~FastTargetRenderer();

  // Renders `scene`'s targets with `channels` (1: the mean of the colour channels, or 3) into
  // targets(), re-rendering only what can differ from the previous call. Refuses an invalid scene or
  // channel count with the previous frame kept as the base; an error while rendering forgets the
  // previous frame (the next call renders in full).
  Result<FastTargetReport> render(const Scene& scene, int channels);

  // targets[c * rows() + v * R + r], R = rows_per_view(): as render_scene_targets_fast.
  const std::vector<float>& targets() const { return targets_; }
  // The same three-channel targets interleaved, [(v * R + r) * 3 + c], as the solver's iterations
  // read them; null for one channel. Why: compositing writes them while its rows are in cache, where
  // a transposition of a stream frame's rendered rows afterwards waited on memory (0.85 ms of a
  // realtime frame, for 13 % of the rows).
  const float* interleaved_targets() const { return interleaved_.empty() ? nullptr : interleaved_.data(); }
  std::int64_t rows_per_view() const { return static_cast<std::int64_t>(pixels_.size()); }
  std::int64_t rows() const { return rows_per_view() * static_cast<std::int64_t>(geometry_.views.size()); }
  // What keeping `scene` for the next frame takes, with `channels` target channels.
  std::uint64_t history_bytes(const Scene& scene, int channels) const;
  const FastTargetGeometry& geometry() const { return geometry_; }

  // The rows whose targets the last render changed when it was incremental (report.full false):
  // runs of rows v * R + r, ascending, each with some channel whose bits differ from the previous
  // frame's. Every other row holds the previous frame's target, bit for bit. Empty after a full
  // render. Why: a stream's block-coordinate solve updates only what these rows see
  // (SolveOptions::skip_unchanged), and about 60 % of the rows a realtime frame re-renders (whole
  // tiles that a change might reach) come out as they were (docs/PERFORMANCE.md, session 17).
  const std::vector<IndexRange>& changed_rows() const { return changed_rows_; }

  // One frame, no stream: what render_scene_targets_fast runs (no change tracking is built and no
  // frame is kept; the scene is not validated again: its callers have).
  static Result<std::vector<float>> render_once(const Scene& scene, FastTargetGeometry geometry, int channels);
  // Forgets the previous frame.
  void reset();

 private:
  struct Tile {
    std::int64_t begin = 0, end = 0;  // into tile_rows_
  };
  struct Box {
    int c0 = 1, c1 = 0, r0 = 1, r1 = 0;  // inclusive plane pixels; empty when c0 > c1
    bool empty() const { return c0 > c1; }
  };
  struct PlaneState {
    double depth_d = 0;
    optics::ImageSampling sampling;
    int color_channels = 0;
    bool has_alpha = false;
    bool empty = false;  // alpha all zero: skipped (as the one-shot path skips it)
    cv::Mat color, alpha;  // the frame's pixels, to find the next frame's changes
    int reach = 0;         // largest focus kernel half size over the views, plane pixels
    std::vector<Box> boxes;  // [family * tiles + tile]: what the tile's taps read of this plane
    // Per row: what the plane contributes, seen[0] its blurred-and-warped alpha, seen[1 + c] its
    // premultiplied colour channel c.
    std::vector<std::vector<float>> seen;
    // A stream's premultiplied colour channels (the targets' channel count), and whether they are
    // those of `color` and `alpha` on every row; an opaque plane's alpha of ones.
    std::vector<cv::Mat> premultiplied;
    bool premultiplied_current = false;
    cv::Mat opaque_alpha;
  };

  FastTargetRenderer(FastTargetGeometry geometry, bool track_changes);
  Status prepare_plane(const ScenePlane& p, PlaneState* st) const;
  // Renders plane `st` (pixels of `p`) into st->seen at the rows of `rows_of_family` (per family,
  // ascending row indices; empty vectors skip the family), or every row when null. `rows_changed`
  // (per plane row, with rows_of_family): the rows whose pixels differ from the previous frame's,
  // the only ones whose kept premultiplied channels are recomputed.
  Status render_plane(const ScenePlane& p, int channels, PlaneState* st, const std::vector<std::vector<std::int32_t>>* rows_of_family,
                      const std::vector<char>* rows_changed = nullptr) const;
  struct RowRun {
    std::int64_t begin = 0, end = 0;  // rows v * R + r, end exclusive
  };
  // targets_ at the listed runs of rows, or every row when null, from the planes' seen. With
  // `differs`, each composited row's byte there says whether some channel's bits changed.
  void composite_rows(const std::vector<RowRun>* runs, int channels, std::uint8_t* differs = nullptr);
  static constexpr std::int64_t kCompositeBlock = 64;  // rows composited at a time
  static void composite_block(const std::vector<const PlaneState*>& visible, int channels, std::int64_t rows, std::int64_t g0,
                              std::int64_t n, float* t, float* interleaved, std::uint8_t* differs);
  Result<FastTargetReport> render_full(const Scene& scene, int channels, std::string reason);

  FastTargetGeometry geometry_;
  std::vector<std::int32_t> pixels_;       // resolved kept pixels
  std::vector<int> family_of_view_;        // views sharing their chief ray (one gaze)
  std::vector<std::vector<int>> families_;
  std::vector<Tile> tiles_;                // non-empty tiles of one view
  std::vector<std::int32_t> tile_rows_;    // row indices (into pixels_) by tile
  std::vector<size_t> order_;              // scene planes front to back
  std::vector<PlaneState> planes_;         // by scene index
  bool track_changes_ = true;              // false: one frame only (render_once)
  int channels_ = 0;                       // of targets_; 0: no previous frame
  std::vector<float> targets_;
  std::vector<float> interleaved_;  // three channels, a kept frame: targets_ interleaved; else empty
  std::vector<IndexRange> changed_rows_;   // of the last incremental render
  std::vector<std::uint8_t> row_differs_;  // scratch: per row, whether the last composite changed it
};

}  // namespace fro::solver::detail
