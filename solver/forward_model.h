// The forward model P: layer images -> retinal images of every view, and its adjoint. One interface
// for the exact model (the ray-approximated PSF, optics.md) and the fast one (a disk blur per layer and
// focus, then a homography warp per layer and gaze along the chief ray).
//
// Buffers are single-channel float (apply_channels/adjoint_channels: C channels interleaved). x holds the layers one after another (layer j at
// layer_offset(j), row-major in its own sampling). y holds, view after view, only the kept retinal
// rows of each view (the "squeezed" projection: step weights drop zero-weight rows).
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "core/status.h"
#include "optics/layer_stack.h"
#include "optics/viewer.h"

namespace fro::solver {

// One retinal image the model renders: a pupil (centre and orientation), a focus, pupil samples.
// For an eye: pupil = optics::pupil_centre(eye, gaze), rotation = gaze_rotation(gaze). For a pinhole
// view of light-field synthesis: pupil = a point of the eye-box, rotation = identity, focus 0, one
// sample at the centre.
struct View {
  optics::Gaze gaze;
  double focus_d = 0;
  optics::Vec3 pupil = optics::Vec3::Zero();
  optics::Mat3 rotation = optics::Mat3::Identity();
  // The view's pupil sampling: every layer's, unless layer_samples gives the layer its own.
  std::vector<optics::PupilSample> samples{{0.0, 0.0}};
  // Per layer (empty: `samples` for every layer): layer j's footprint is the mean over
  // layer_samples[j] (weight 1 / N_j). A layer near the focus has a small footprint that few
  // samples cover; a far one needs more (solver/adaptive.h).
  std::vector<std::vector<optics::PupilSample>> layer_samples;

  const std::vector<optics::PupilSample>& samples_of_layer(size_t layer) const {
    return layer_samples.empty() ? samples : layer_samples[layer];
  }
};
// The eye's view for a gaze and focus, `pupil_samples` per side on every layer.
View eye_view(const optics::ViewerModel& eye, const optics::Gaze& gaze, double focus_d, int pupil_samples);
// The same with a count per layer (samples_per_layer[j] per side on layer j, one entry per layer):
// `samples` is the largest count's grid; layer_samples stays empty when every count is the same, so
// such a view is the one of the overload above.
View eye_view(const optics::ViewerModel& eye, const optics::Gaze& gaze, double focus_d, const std::vector<int>& samples_per_layer);
// The samples a view's exact targets use: the scene has no layers, so the largest per-layer
// sampling (the finest estimate of the pupil's mean that the view takes anywhere), or `samples`.
const std::vector<optics::PupilSample>& scene_samples(const View& view);

enum class ModelKind { kExact, kFast };
std::string to_string(ModelKind kind);
Result<ModelKind> parse_model_kind(const std::string& text);

struct ModelSetup {
  optics::LayerStack stack;
  optics::ImageSampling retina;
  std::vector<View> views;
  // Retinal pixel indices (row-major in `retina`) kept in every view, ascending. Empty: all pixels.
  std::vector<std::int32_t> kept_rows;
  // exact: precompute the merged sparse rows when they fit in this many bytes, else stay matrix-free.
  std::uint64_t precompute_budget_bytes = 0;
};
Status validate(const ModelSetup& setup);

// A half-open range [begin, end) of rows of y or of columns of x.
struct IndexRange {
  std::int64_t begin = 0, end = 0;
};
// The indices a list of disjoint ranges holds.
std::int64_t range_count(const std::vector<IndexRange>& ranges);

// A block of the problem for block-coordinate updates (issue 4: "when streaming, unchanged tiles are
// skipped"). When a stream's targets change on a few rows, a solve may update only `columns`, the
// layer pixels those rows see, from the residual of `rows`, every row that sees one of those
// columns. Because `rows` holds every such row, P^T restricted to `rows` is exact on `columns`, and
// an update of `columns` changes P x on `rows` only: everything else of the problem is skipped, and
// what is computed is the block-coordinate method itself, not an approximation of it. Made by
// ForwardModel::make_block; a model keeps its own data for the block's products in a subclass (a
// block made by another model goes through the generic products: whole products, kept on the block).
class ProblemBlock {
 public:
  virtual ~ProblemBlock() = default;
  std::vector<IndexRange> rows;     // of y, ascending and disjoint
  std::vector<IndexRange> columns;  // of x, ascending and disjoint
  std::int64_t row_count() const { return range_count(rows); }
  std::int64_t column_count() const { return range_count(columns); }
};

class ForwardModel {
 public:
  virtual ~ForwardModel() = default;
  virtual std::string name() const = 0;

  const ModelSetup& setup() const { return setup_; }
  int num_layers() const { return static_cast<int>(setup_.stack.layers.size()); }
  int num_views() const { return static_cast<int>(setup_.views.size()); }
  std::int64_t layer_offset(int j) const { return layer_offsets_[j]; }
  std::int64_t cols() const { return layer_offsets_.back(); }         // size of x
  std::int64_t rows_per_view() const { return static_cast<std::int64_t>(kept_rows_.size()); }
  std::int64_t rows() const { return rows_per_view() * num_views(); }  // size of y
  std::int64_t view_offset(int view) const { return rows_per_view() * view; }
  // The kept retinal pixel indices of a view (the same for every view of one model).
  const std::vector<std::int32_t>& kept_rows(int /*view*/) const { return kept_rows_; }

  // y = P x (overwrites y).
  virtual void apply(const float* x, float* y) const = 0;
  // x = P^T y (overwrites x).
  virtual void adjoint(const float* y, float* x) const = 0;
  // The same products over C channels at once, interleaved pixel-major: x[i * C + c] (i < cols()),
  // y[r * C + c] (r < rows()). Channel c of the result equals apply/adjoint of channel c alone, to
  // float rounding. Models that share their geometry across channels override these to load it
  // once for all C values; the default de-interleaves and calls apply/adjoint per channel. C = 1 is
  // apply/adjoint itself. C must be >= 1.
  virtual void apply_channels(const float* x, float* y, int C) const;
  virtual void adjoint_channels(const float* y, float* x, int C) const;
  // Block-coordinate products (ProblemBlock). make_block: the block of the layer pixels that
  // `changed_rows` (rows of y, ascending and disjoint) see; Unsupported for a model that cannot
  // bound its rows' footprints (the solve then updates everything), InvalidArgument for ranges out
  // of order or outside y.
  virtual Result<std::unique_ptr<ProblemBlock>> make_block(const std::vector<IndexRange>& changed_rows) const;
  // y = P x on block.rows, C interleaved channels; y elsewhere is not written. Each value is the
  // bits apply_channels gives it.
  virtual void apply_block(const ProblemBlock& block, const float* x, float* y, int C) const;
  // x = P^T y on block.columns, y read on block.rows only (elsewhere it may hold anything); x
  // elsewhere is left undefined. Each value on block.columns is the bits adjoint_channels gives it.
  virtual void adjoint_block(const ProblemBlock& block, const float* y, float* x, int C) const;
  // What SART needs: P 1 and P^T w (w = per-row weights, or all ones when null).
  virtual std::vector<float> row_sums() const;
  virtual std::vector<float> column_sums(const float* row_weights) const;

  // Bytes the model holds (precomputed rows, kernels, geometry).
  virtual std::uint64_t memory_bytes() const = 0;
  // Seconds spent building it.
  double setup_seconds() const { return setup_seconds_; }

 protected:
  explicit ForwardModel(ModelSetup setup);
  ModelSetup setup_;
  std::vector<std::int64_t> layer_offsets_;
  std::vector<std::int32_t> kept_rows_;
  double setup_seconds_ = 0;
};

// Estimated bytes of the model (before building it), for the memory check.
std::uint64_t estimate_model_bytes(ModelKind kind, const ModelSetup& setup);

// Builds a model; refuses bad setups. The exact model precomputes its rows when they fit.
Result<std::unique_ptr<ForwardModel>> make_forward_model(ModelKind kind, ModelSetup setup);

}  // namespace fro::solver
