#include "solver/baseline/assembled_projection.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <string>

namespace fro::solver::baseline {
namespace {

using Clock = std::chrono::steady_clock;
double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

Status check_finite(double x, const std::string& name) {
  if (std::isnan(x)) return InvalidArgument(name + " is NaN");
  if (!std::isfinite(x)) return InvalidArgument(name + " is infinite");
  return Status::Ok();
}

// Everything a row needs that depends only on its view.
struct ViewGeometry {
  optics::Mat3 rotation;
  optics::Vec3 pupil;
  double focus_d;
};

ViewGeometry view_geometry(const BaselineSpec& spec, int view) {
  const optics::Gaze g = view_gaze(spec, view);
  return {optics::gaze_rotation(g), optics::pupil_centre(spec.viewer, g), view_focus_d(spec, view)};
}

// Accumulates one row's entries over a dense scratch of all unknowns, touching only what it uses:
// O(1) per contribution, then a sort of the (few) distinct columns.
class RowAccumulator {
 public:
  explicit RowAccumulator(std::int64_t columns) : sum_(static_cast<size_t>(columns), 0.0), used_(static_cast<size_t>(columns), 0) {}

  void add(std::int64_t column, double w) {
    const auto c = static_cast<size_t>(column);
    if (!used_[c]) {
      used_[c] = 1;
      touched_.push_back(static_cast<std::int32_t>(column));
    }
    sum_[c] += w;
  }
  // Sorted distinct columns of this row; call take() after reading them.
  const std::vector<std::int32_t>& sorted_columns() {
    std::sort(touched_.begin(), touched_.end());
    return touched_;
  }
  double take(std::int32_t column) {
    const auto c = static_cast<size_t>(column);
    const double v = sum_[c];
    sum_[c] = 0;
    used_[c] = 0;
    return v;
  }
  void clear() { touched_.clear(); }

 private:
  std::vector<double> sum_;
  std::vector<unsigned char> used_;
  std::vector<std::int32_t> touched_;
};

// Adds the pupil-sample mean for retinal pixel (row i, col j) of a view into `acc` (unnormalised:
// each sample adds weight 1 split over its interpolation neighbours; divide by the sample count).
void accumulate_row(const BaselineSpec& spec, const ViewGeometry& view, const std::vector<optics::PupilSample>& samples,
                    const std::vector<std::int64_t>& layer_offsets, int i, int j, RowAccumulator* acc) {
  const double u = spec.retina.u_of_col(j);
  const double v = spec.retina.v_of_row(i);
  for (const optics::PupilSample& s : samples) {
    const optics::Ray ray = optics::retinal_ray(spec.viewer, view.rotation, view.pupil, u, v, view.focus_d, s);
    for (size_t layer = 0; layer < spec.stack.layers.size(); ++layer) {
      const optics::Layer& L = spec.stack.layers[layer];
      optics::PixelCoord pc;
      if (!optics::hit_layer_pixel(ray, L, &pc)) continue;
      const int w = L.sampling.width, h = L.sampling.height;
      const std::int64_t base = layer_offsets[layer];
      // The project's edge convention (solver/ray_geometry.h): a hit within half a pixel of the
      // outermost centres reads the edge pixel (clamped); beyond that it reads black.
      if (!(pc.col >= -0.5 && pc.col <= w - 0.5 && pc.row >= -0.5 && pc.row <= h - 0.5)) continue;
      const double col = std::clamp(pc.col, 0.0, w - 1.0), rowc = std::clamp(pc.row, 0.0, h - 1.0);
      if (spec.interpolation == LayerInterpolation::kNearest) {
        const auto c = std::min<std::int64_t>(static_cast<std::int64_t>(std::floor(col + 0.5)), w - 1);
        const auto r = std::min<std::int64_t>(static_cast<std::int64_t>(std::floor(rowc + 0.5)), h - 1);
        acc->add(base + r * w + c, 1.0);
        continue;
      }
      const std::int64_t c0 = std::min<std::int64_t>(static_cast<std::int64_t>(col), std::max(w - 2, 0));
      const std::int64_t r0 = std::min<std::int64_t>(static_cast<std::int64_t>(rowc), std::max(h - 2, 0));
      const double fc = w > 1 ? col - static_cast<double>(c0) : 0.0, fr = h > 1 ? rowc - static_cast<double>(r0) : 0.0;
      for (int dr = 0; dr < 2; ++dr) {
        const double wr = dr ? fr : 1.0 - fr;
        if (wr == 0) continue;  // also covers one-pixel-high layers (fr = 0)
        for (int dc = 0; dc < 2; ++dc) {
          const double wgt = wr * (dc ? fc : 1.0 - fc);
          if (wgt == 0) continue;  // a hit exactly on a pixel centre adds no neighbour entries
          acc->add(base + (r0 + dr) * w + c0 + dc, wgt);
        }
      }
    }
  }
}

std::vector<std::int64_t> offsets_of(const BaselineSpec& spec) {
  std::vector<std::int64_t> off{0};
  for (const optics::Layer& L : spec.stack.layers) off.push_back(off.back() + L.sampling.pixel_count());
  return off;
}

// Retinal pixels that carry weight, with their weight; the same for every view (eccentricity is
// measured from the gaze axis in the eye's own frame).
struct WeightedPixel {
  std::int32_t pixel;
  double weight;
};
std::vector<WeightedPixel> weighted_pixels(const BaselineSpec& spec) {
  std::vector<WeightedPixel> out;
  for (int i = 0; i < spec.retina.height; ++i) {
    const double v = spec.retina.v_of_row(i);
    for (int j = 0; j < spec.retina.width; ++j) {
      const double u = spec.retina.u_of_col(j);
      const double ecc = optics::rad_to_deg(std::atan(std::hypot(u, v)));
      const double w = row_weight(spec, ecc);
      if (w > 0) out.push_back({i * spec.retina.width + j, w});
    }
  }
  return out;
}

std::int64_t bytes_for(std::int64_t rows, std::int64_t entries, size_t scalar_bytes) {
  return entries * static_cast<std::int64_t>(scalar_bytes + sizeof(std::int32_t)) + (rows + 1) * 4;
}

bool channel_ok(const cv::Mat& m, int channel) {
  return m.depth() == CV_32F && (m.channels() == 1 || m.channels() == 3) && channel >= 0 &&
         (m.channels() == 3 ? channel < 3 : channel == 0);
}

}  // namespace

int view_count(const BaselineSpec& spec) { return static_cast<int>(spec.focal_depths_d.size() * spec.gazes.size()); }
optics::Gaze view_gaze(const BaselineSpec& spec, int view) { return spec.gazes[static_cast<size_t>(view) % spec.gazes.size()]; }
double view_focus_d(const BaselineSpec& spec, int view) { return spec.focal_depths_d[static_cast<size_t>(view) / spec.gazes.size()]; }
std::int64_t unknown_count(const BaselineSpec& spec) { return offsets_of(spec).back(); }

double row_weight(const BaselineSpec& spec, double ecc_deg) {
  switch (spec.weights) {
    case WeightModel::kUniform: return 1.0;
    case WeightModel::kStep: return ecc_deg <= spec.fovea_radius_deg ? 1.0 : 0.0;
    case WeightModel::kAcuity: {
      const double omega = spec.acuity_omega0_deg + spec.acuity_slope * ecc_deg;
      const double r = spec.acuity_omega0_deg / omega;
      return r * r;
    }
  }
  return 0.0;
}

Status validate(const BaselineSpec& spec) {
  FRO_RETURN_IF_ERROR(optics::validate(spec.stack));
  FRO_RETURN_IF_ERROR(optics::validate(spec.viewer));
  FRO_RETURN_IF_ERROR(optics::validate(spec.retina, "retina"));
  if (spec.focal_depths_d.empty()) return InvalidArgument("focal_depths_d: needs at least one focal depth");
  if (spec.gazes.empty()) return InvalidArgument("gazes: needs at least one gaze");
  for (size_t a = 0; a < spec.focal_depths_d.size(); ++a) {
    const std::string name = "focal_depths_d[" + std::to_string(a) + "]";
    FRO_RETURN_IF_ERROR(check_finite(spec.focal_depths_d[a], name));
    if (spec.focal_depths_d[a] < 0) return InvalidArgument(name + " must be >= 0 diopters, got " + std::to_string(spec.focal_depths_d[a]));
  }
  for (size_t k = 0; k < spec.gazes.size(); ++k)
    FRO_RETURN_IF_ERROR(optics::validate(spec.gazes[k]).with_context("gazes[" + std::to_string(k) + "]"));
  if (spec.pupil_samples_per_side < 1 || spec.pupil_samples_per_side > 64)
    return InvalidArgument("pupil_samples_per_side must be in [1, 64], got " + std::to_string(spec.pupil_samples_per_side));
  FRO_RETURN_IF_ERROR(check_finite(spec.fovea_radius_deg, "fovea_radius_deg"));
  if (spec.weights == WeightModel::kStep && spec.fovea_radius_deg <= 0)
    return InvalidArgument("fovea_radius_deg must be > 0 with step weights, got " + std::to_string(spec.fovea_radius_deg));
  FRO_RETURN_IF_ERROR(check_finite(spec.acuity_omega0_deg, "acuity_omega0_deg"));
  FRO_RETURN_IF_ERROR(check_finite(spec.acuity_slope, "acuity_slope"));
  if (spec.weights == WeightModel::kAcuity && (spec.acuity_omega0_deg <= 0 || spec.acuity_slope < 0))
    return InvalidArgument("acuity weights need acuity_omega0_deg > 0 and acuity_slope >= 0");
  if (unknown_count(spec) > INT32_MAX) return InvalidArgument("layers: more than 2^31 pixels in total");
  if (spec.max_matrix_bytes <= 0) return InvalidArgument("max_matrix_bytes must be > 0");
  return Status::Ok();
}

Result<SizeEstimate> estimate_size(const BaselineSpec& spec, int row_stride) {
  FRO_RETURN_IF_ERROR(validate(spec));
  if (row_stride < 1) return InvalidArgument("row_stride must be >= 1, got " + std::to_string(row_stride));
  const auto t0 = Clock::now();
  const std::vector<WeightedPixel> pixels = weighted_pixels(spec);
  const std::vector<std::int64_t> offsets = offsets_of(spec);
  const auto samples = optics::pupil_samples(spec.viewer.pupil_radius_m, spec.pupil_samples_per_side);
  RowAccumulator acc(offsets.back());
  SizeEstimate e;
  e.rows = static_cast<std::int64_t>(pixels.size()) * view_count(spec);
  e.columns = offsets.back();
  std::int64_t measured_rows = 0, measured_entries = 0;
  std::int64_t global_row = 0;
  for (int view = 0; view < view_count(spec); ++view) {
    const ViewGeometry geo = view_geometry(spec, view);
    // Start each view's walk at a different phase so that a stride does not always land on the
    // same retinal pixels.
    for (std::int64_t r = (row_stride - global_row % row_stride) % row_stride; r < static_cast<std::int64_t>(pixels.size());
         r += row_stride) {
      const int pixel = pixels[static_cast<size_t>(r)].pixel;
      accumulate_row(spec, geo, samples, offsets, pixel / spec.retina.width, pixel % spec.retina.width, &acc);
      for (std::int32_t c : acc.sorted_columns()) acc.take(c);
      measured_entries += static_cast<std::int64_t>(acc.sorted_columns().size());
      acc.clear();
      ++measured_rows;
    }
    global_row += static_cast<std::int64_t>(pixels.size());
  }
  e.entries_per_row = measured_rows ? static_cast<double>(measured_entries) / static_cast<double>(measured_rows) : 0.0;
  e.entries = row_stride == 1 ? measured_entries : static_cast<std::int64_t>(std::llround(e.entries_per_row * static_cast<double>(e.rows)));
  e.matrix_bytes = bytes_for(e.rows, e.entries, sizeof(float));
  e.seconds = seconds_since(t0);
  return e;
}

template <typename Scalar>
Result<AssembledProjection<Scalar>> assemble_projection(const BaselineSpec& spec) {
  FRO_ASSIGN_OR_RETURN(SizeEstimate est, estimate_size(spec));
  const std::int64_t est_bytes = bytes_for(est.rows, est.entries, sizeof(Scalar));
  // Allow 5 % over the estimate before refusing: the extrapolation is not exact.
  if (static_cast<double>(est_bytes) > 1.05 * static_cast<double>(spec.max_matrix_bytes))
    return ResourceExhausted("assembled projection: about " + std::to_string(est.entries) + " entries (" +
                             std::to_string(est_bytes >> 20) + " MiB) exceed max_matrix_bytes (" +
                             std::to_string(spec.max_matrix_bytes >> 20) + " MiB); use a smaller retina, fewer views or samples");
  if (est.entries > INT32_MAX) return ResourceExhausted("assembled projection: more than 2^31 entries (Eigen's int32 index)");

  const auto t0 = Clock::now();
  AssembledProjection<Scalar> out;
  out.layer_offsets = offsets_of(spec);
  const std::vector<WeightedPixel> pixels = weighted_pixels(spec);
  const auto samples = optics::pupil_samples(spec.viewer.pupil_radius_m, spec.pupil_samples_per_side);
  const double inv_samples = 1.0 / static_cast<double>(samples.size());
  const std::int64_t rows = est.rows;
  out.matrix.resize(static_cast<std::int32_t>(rows), static_cast<std::int32_t>(out.layer_offsets.back()));
  out.matrix.reserve(static_cast<std::int64_t>(1.02 * static_cast<double>(est.entries)) + 64);
  out.rows.reserve(static_cast<size_t>(rows));
  out.row_weights.reserve(static_cast<size_t>(rows));
  RowAccumulator acc(out.layer_offsets.back());
  std::int32_t row = 0;
  for (int view = 0; view < view_count(spec); ++view) {
    const ViewGeometry geo = view_geometry(spec, view);
    for (const WeightedPixel& p : pixels) {
      accumulate_row(spec, geo, samples, out.layer_offsets, p.pixel / spec.retina.width, p.pixel % spec.retina.width, &acc);
      out.matrix.startVec(row);
      for (std::int32_t c : acc.sorted_columns()) out.matrix.insertBack(row, c) = static_cast<Scalar>(acc.take(c) * inv_samples);
      acc.clear();
      out.rows.push_back({view, p.pixel});
      out.row_weights.push_back(static_cast<Scalar>(p.weight));
      ++row;
    }
  }
  out.matrix.finalize();
  out.summary.rows = rows;
  out.summary.entries = out.matrix.nonZeros();
  out.summary.matrix_bytes = bytes_for(rows, out.summary.entries, sizeof(Scalar));
  out.summary.pupil_samples = static_cast<int>(samples.size());
  out.summary.seconds = seconds_since(t0) + est.seconds;
  return out;
}

template <typename Scalar>
Result<Eigen::Matrix<Scalar, Eigen::Dynamic, 1>> gather_targets(const AssembledProjection<Scalar>& projection,
                                                                 const BaselineSpec& spec, const std::vector<cv::Mat>& targets,
                                                                 int channel) {
  if (static_cast<int>(targets.size()) != view_count(spec))
    return InvalidArgument("targets: expected " + std::to_string(view_count(spec)) + " views (focus-major), got " +
                           std::to_string(targets.size()));
  for (size_t v = 0; v < targets.size(); ++v) {
    const cv::Mat& t = targets[v];
    if (t.cols != spec.retina.width || t.rows != spec.retina.height)
      return InvalidArgument("targets[" + std::to_string(v) + "]: expected " + std::to_string(spec.retina.width) + "x" +
                             std::to_string(spec.retina.height) + ", got " + std::to_string(t.cols) + "x" + std::to_string(t.rows));
    if (!channel_ok(t, channel))
      return InvalidArgument("targets[" + std::to_string(v) + "]: needs CV_32FC1 or CV_32FC3 with channel " + std::to_string(channel));
  }
  Eigen::Matrix<Scalar, Eigen::Dynamic, 1> b(static_cast<Eigen::Index>(projection.rows.size()));
  for (size_t r = 0; r < projection.rows.size(); ++r) {
    const cv::Mat& t = targets[static_cast<size_t>(projection.rows[r].view)];
    const int px = projection.rows[r].pixel;
    const float* line = t.ptr<float>(px / t.cols);
    b[static_cast<Eigen::Index>(r)] = static_cast<Scalar>(line[(px % t.cols) * t.channels() + channel]);
  }
  return b;
}

template <typename Scalar>
Result<Eigen::Matrix<Scalar, Eigen::Dynamic, 1>> pack_layers(const BaselineSpec& spec, const std::vector<cv::Mat>& layers, int channel) {
  if (layers.size() != spec.stack.layers.size())
    return InvalidArgument("layers: expected " + std::to_string(spec.stack.layers.size()) + " images, got " + std::to_string(layers.size()));
  const std::vector<std::int64_t> off = offsets_of(spec);
  Eigen::Matrix<Scalar, Eigen::Dynamic, 1> l(static_cast<Eigen::Index>(off.back()));
  for (size_t j = 0; j < layers.size(); ++j) {
    const cv::Mat& m = layers[j];
    const optics::ImageSampling& s = spec.stack.layers[j].sampling;
    if (m.cols != s.width || m.rows != s.height || !channel_ok(m, channel))
      return InvalidArgument("layers[" + std::to_string(j) + "]: needs CV_32FC1/3 of " + std::to_string(s.width) + "x" +
                             std::to_string(s.height) + " with channel " + std::to_string(channel));
    for (int i = 0; i < m.rows; ++i) {
      const float* line = m.ptr<float>(i);
      for (int c = 0; c < m.cols; ++c)
        l[static_cast<Eigen::Index>(off[j] + static_cast<std::int64_t>(i) * m.cols + c)] = static_cast<Scalar>(line[c * m.channels() + channel]);
    }
  }
  return l;
}

template <typename Scalar>
std::vector<cv::Mat> unpack_layers(const BaselineSpec& spec, const Eigen::Matrix<Scalar, Eigen::Dynamic, 1>& l) {
  const std::vector<std::int64_t> off = offsets_of(spec);
  std::vector<cv::Mat> out;
  for (size_t j = 0; j < spec.stack.layers.size(); ++j) {
    const optics::ImageSampling& s = spec.stack.layers[j].sampling;
    cv::Mat m(s.height, s.width, CV_32FC1);
    for (int i = 0; i < s.height; ++i)
      for (int c = 0; c < s.width; ++c) m.at<float>(i, c) = static_cast<float>(l[static_cast<Eigen::Index>(off[j] + static_cast<std::int64_t>(i) * s.width + c)]);
    out.push_back(m);
  }
  return out;
}

template <typename Scalar>
std::vector<cv::Mat> render_views(const AssembledProjection<Scalar>& projection, const BaselineSpec& spec,
                                  const Eigen::Matrix<Scalar, Eigen::Dynamic, 1>& l) {
  std::vector<cv::Mat> out;
  for (int v = 0; v < view_count(spec); ++v) out.emplace_back(spec.retina.height, spec.retina.width, CV_32FC1, cv::Scalar(0));
  const Eigen::Matrix<Scalar, Eigen::Dynamic, 1> r = projection.matrix * l;
  for (size_t k = 0; k < projection.rows.size(); ++k) {
    const RowOrigin& o = projection.rows[k];
    out[static_cast<size_t>(o.view)].at<float>(o.pixel / spec.retina.width, o.pixel % spec.retina.width) =
        static_cast<float>(r[static_cast<Eigen::Index>(k)]);
  }
  return out;
}

#define FRO_BASELINE_INSTANTIATE(S)                                                                                      \
  template Result<AssembledProjection<S>> assemble_projection<S>(const BaselineSpec&);                                  \
  template Result<Eigen::Matrix<S, Eigen::Dynamic, 1>> gather_targets<S>(const AssembledProjection<S>&, const BaselineSpec&, \
                                                                         const std::vector<cv::Mat>&, int);             \
  template Result<Eigen::Matrix<S, Eigen::Dynamic, 1>> pack_layers<S>(const BaselineSpec&, const std::vector<cv::Mat>&, int); \
  template std::vector<cv::Mat> unpack_layers<S>(const BaselineSpec&, const Eigen::Matrix<S, Eigen::Dynamic, 1>&);     \
  template std::vector<cv::Mat> render_views<S>(const AssembledProjection<S>&, const BaselineSpec&,                     \
                                                const Eigen::Matrix<S, Eigen::Dynamic, 1>&);
FRO_BASELINE_INSTANTIATE(float)
FRO_BASELINE_INSTANTIATE(double)
#undef FRO_BASELINE_INSTANTIATE

}  // namespace fro::solver::baseline
