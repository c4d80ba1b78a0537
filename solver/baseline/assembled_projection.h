// The baseline users have today, as the paper describes it (Lee et al. 2018, Sec. III-B, IV-A): the
// ray-approximated PSF of every (focus, gaze) view ASSEMBLED into one sparse projection matrix
// (Eigen, row-major), rows of zero weight dropped (the paper's "squeezed" matrix), and solved with
// plain single-threaded SART (solver/baseline/sart.h).
//
// It is built straight from optics/ (viewer.h, layer_stack.h) and never calls the solver's forward
// models, so it also serves as an independent cross-check of the solver's exact model.
//
// Layout. The unknown vector l stacks the layers, one channel: l = [layer 0 row-major, layer 1, ...].
// Views are ordered focus-major: view v = a * gazes + k. Each matrix row is one retinal pixel of one
// view; `rows[r]` says which. Entries are the mean over pupil samples of the interpolation weights
// at the sample's hit on each layer (optics.md, "Thin-lens eye and the ray-approximated PSF"); a
// sample that misses a layer adds nothing there (the panel is black outside), so rows near the
// border may sum to less than the number of layers.
#pragma once

#include <cstdint>
#include <utility>
#include <vector>

#include <Eigen/SparseCore>
#include <opencv2/core.hpp>

#include "core/status.h"
#include "optics/layer_stack.h"
#include "optics/sampling.h"
#include "optics/viewer.h"

namespace fro::solver::baseline {

// How a ray's hit on a layer becomes matrix entries. Either way, a hit within half a pixel of the
// outermost pixel centres reads the edge pixel, and a hit beyond reads black (adds nothing): the
// convention of the solver's exact model (solver/ray_geometry.h), so that the two can be compared.
enum class LayerInterpolation {
  kNearest,   // the pixel whose centre is nearest
  kBilinear,  // the four surrounding pixel centres
};

// Weights (optics.md, Eq. 5). Rows of weight 0 are dropped, never multiplied by zero.
enum class WeightModel {
  kUniform,  // w = 1 everywhere
  kStep,     // w = 1 for eccentricity <= fovea_radius_deg, else the row is dropped
  kAcuity,   // w = (omega_0 / (omega_0 + m e))^2
};

struct BaselineSpec {
  optics::LayerStack stack = optics::LayerStack::paper_system2();
  optics::ViewerModel viewer = optics::ViewerModel::paper_eye();
  optics::ImageSampling retina{1200, 600, 38.0, 19.0};
  std::vector<double> focal_depths_d{0.4, 0.55, 0.7, 0.85, 1.0};
  std::vector<optics::Gaze> gazes{{-15, 0}, {-10, 0}, {-5, 0}, {0, 0}, {5, 0}, {10, 0}, {15, 0}};
  int pupil_samples_per_side = 11;  // the paper: 11 x 11, clipped to the disk
  LayerInterpolation interpolation = LayerInterpolation::kBilinear;
  WeightModel weights = WeightModel::kStep;
  double fovea_radius_deg = 4.0;             // step model: the central 8 degrees
  double acuity_omega0_deg = 1.0 / 48.0;     // acuity model (Guenter et al. 2012)
  double acuity_slope = 0.0275;              // minimum angle of resolution grows 1.65 arcmin/deg
  // Assembly is refused (ResourceExhausted, before allocating) when the estimate exceeds this.
  std::int64_t max_matrix_bytes = std::int64_t{6} << 30;
};

// Refuses empty focus or gaze lists, bad samplings, NaN or out-of-domain depths and gazes, sample
// counts outside [1, 64], a non-positive fovea radius with step weights. Messages name the field.
Status validate(const BaselineSpec& spec);

int view_count(const BaselineSpec& spec);
optics::Gaze view_gaze(const BaselineSpec& spec, int view);
double view_focus_d(const BaselineSpec& spec, int view);
// Total layer pixels: the length of l for one channel.
std::int64_t unknown_count(const BaselineSpec& spec);

// The weight of a retinal pixel at eccentricity `ecc_deg` (0 = dropped).
double row_weight(const BaselineSpec& spec, double ecc_deg);

// Before assembling: how big will the matrix be? Rows are counted exactly; entries per row are
// measured on every `row_stride`-th row and extrapolated (exact for row_stride = 1).
struct SizeEstimate {
  std::int64_t rows = 0;
  std::int64_t columns = 0;
  double entries_per_row = 0;
  std::int64_t entries = 0;
  // Values (4 bytes as float) + column indices (4) + row starts: what the float matrix holds.
  std::int64_t matrix_bytes = 0;
  double seconds = 0;
};
Result<SizeEstimate> estimate_size(const BaselineSpec& spec, int row_stride = 97);

struct RowOrigin {
  std::int32_t view;   // focus-major view index
  std::int32_t pixel;  // retinal pixel, row * width + col
};

template <typename Scalar>
struct AssembledProjection {
  using Matrix = Eigen::SparseMatrix<Scalar, Eigen::RowMajor, std::int32_t>;
  Matrix matrix;                    // unweighted P, rows of weight 0 already dropped
  std::vector<RowOrigin> rows;      // one per matrix row
  std::vector<Scalar> row_weights;  // the diagonal of W (all 1 for uniform/step)
  std::vector<std::int64_t> layer_offsets;  // where layer j starts in l; back() = l's length

  struct Summary {
    std::int64_t rows = 0, entries = 0, matrix_bytes = 0;
    int pupil_samples = 0;  // after clipping to the disk
    double seconds = 0;
  } summary;

  AssembledProjection() = default;
  // Eigen 3.4's SparseMatrix has no move constructor: returning one through Result<> would copy the
  // whole matrix (twice: 1.5 GB peak for the 500 MB offline matrix). Moves swap it instead.
  AssembledProjection(AssembledProjection&& other) noexcept { *this = std::move(other); }
  AssembledProjection& operator=(AssembledProjection&& other) noexcept {
    matrix.swap(other.matrix);
    rows.swap(other.rows);
    row_weights.swap(other.row_weights);
    layer_offsets.swap(other.layer_offsets);
    summary = other.summary;
    return *this;
  }
  AssembledProjection(const AssembledProjection&) = delete;
  AssembledProjection& operator=(const AssembledProjection&) = delete;
};

// Assembles P, single-threaded (as the paper). Refuses (ResourceExhausted) before allocating when
// estimate_size() says the matrix would exceed spec.max_matrix_bytes.
template <typename Scalar>
Result<AssembledProjection<Scalar>> assemble_projection(const BaselineSpec& spec);

// The weighted right-hand side: b_r = target[view](pixel) for each row, from one channel of the
// per-view targets (CV_32FC1 or CV_32FC3, retina-sized, view order as above).
template <typename Scalar>
Result<Eigen::Matrix<Scalar, Eigen::Dynamic, 1>> gather_targets(const AssembledProjection<Scalar>& projection,
                                                                 const BaselineSpec& spec,
                                                                 const std::vector<cv::Mat>& targets, int channel);

// Packs one channel of the layer images (CV_32FC1/3, layer-sized) into l, and back.
template <typename Scalar>
Result<Eigen::Matrix<Scalar, Eigen::Dynamic, 1>> pack_layers(const BaselineSpec& spec, const std::vector<cv::Mat>& layers,
                                                             int channel);
template <typename Scalar>
std::vector<cv::Mat> unpack_layers(const BaselineSpec& spec, const Eigen::Matrix<Scalar, Eigen::Dynamic, 1>& l);

// Retinal images r = P l, one CV_32FC1 per view; pixels without a row (dropped) are 0.
template <typename Scalar>
std::vector<cv::Mat> render_views(const AssembledProjection<Scalar>& projection, const BaselineSpec& spec,
                                  const Eigen::Matrix<Scalar, Eigen::Dynamic, 1>& l);

}  // namespace fro::solver::baseline
