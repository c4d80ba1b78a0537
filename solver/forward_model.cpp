#include "solver/forward_model.h"

#include <omp.h>

#ifdef __AVX2__
#include <immintrin.h>
#endif

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <mutex>
#include <new>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "solver/ray_geometry.h"

namespace fro::solver {

using detail::BilinearTap;
using detail::PlaneMap;

View eye_view(const optics::ViewerModel& eye, const optics::Gaze& gaze, double focus_d, int pupil_samples) {
  View v;
  v.gaze = gaze;
  v.focus_d = focus_d;
  v.pupil = optics::pupil_centre(eye, gaze);
  v.rotation = optics::gaze_rotation(gaze);
  v.samples = optics::pupil_samples(eye.pupil_radius_m, pupil_samples);
  return v;
}

View eye_view(const optics::ViewerModel& eye, const optics::Gaze& gaze, double focus_d, const std::vector<int>& samples_per_layer) {
  if (samples_per_layer.empty()) return eye_view(eye, gaze, focus_d, 1);
  const int largest = *std::max_element(samples_per_layer.begin(), samples_per_layer.end());
  View v = eye_view(eye, gaze, focus_d, largest);
  if (std::all_of(samples_per_layer.begin(), samples_per_layer.end(), [&](int n) { return n == largest; })) return v;
  for (int n : samples_per_layer) v.layer_samples.push_back(optics::pupil_samples(eye.pupil_radius_m, n));
  return v;
}

const std::vector<optics::PupilSample>& scene_samples(const View& view) {
  const std::vector<optics::PupilSample>* best = view.layer_samples.empty() ? &view.samples : &view.layer_samples.front();
  for (const auto& ls : view.layer_samples)
    if (ls.size() > best->size()) best = &ls;
  return *best;
}

std::string to_string(ModelKind kind) { return kind == ModelKind::kExact ? "exact" : "fast"; }

Result<ModelKind> parse_model_kind(const std::string& t) {
  if (t == "exact") return ModelKind::kExact;
  if (t == "fast") return ModelKind::kFast;
  return InvalidArgument("model: expected exact|fast, got '" + t + "'");
}

Status validate(const ModelSetup& s) {
  FRO_RETURN_IF_ERROR(optics::validate(s.stack));
  FRO_RETURN_IF_ERROR(optics::validate(s.retina, "retina"));
  if (s.views.empty()) return InvalidArgument("model: needs at least one view");
  for (size_t i = 0; i < s.views.size(); ++i) {
    const View& v = s.views[i];
    if (v.samples.empty()) return InvalidArgument("model: view " + std::to_string(i) + " has no pupil samples");
    if (!v.layer_samples.empty() && v.layer_samples.size() != s.stack.layers.size())
      return InvalidArgument("model: view " + std::to_string(i) + " layer_samples has " + std::to_string(v.layer_samples.size()) +
                             " entries for " + std::to_string(s.stack.layers.size()) + " layers (or leave it empty)");
    for (size_t j = 0; j < v.layer_samples.size(); ++j)
      if (v.layer_samples[j].empty())
        return InvalidArgument("model: view " + std::to_string(i) + " layer_samples[" + std::to_string(j) + "] has no pupil samples");
    if (!std::isfinite(v.focus_d) || v.focus_d < 0)
      return InvalidArgument("model: view " + std::to_string(i) + " focus_d must be finite and >= 0");
    if (!v.pupil.allFinite() || !v.rotation.allFinite())
      return InvalidArgument("model: view " + std::to_string(i) + " has a non-finite pupil or rotation");
  }
  const std::int64_t n = s.retina.pixel_count();
  for (size_t i = 0; i < s.kept_rows.size(); ++i) {
    if (s.kept_rows[i] < 0 || s.kept_rows[i] >= n || (i > 0 && s.kept_rows[i] <= s.kept_rows[i - 1]))
      return InvalidArgument("model: kept_rows must be ascending retinal pixel indices in [0, " + std::to_string(n) + ")");
  }
  return Status::Ok();
}

ForwardModel::ForwardModel(ModelSetup setup) : setup_(std::move(setup)) {
  layer_offsets_.push_back(0);
  for (const auto& l : setup_.stack.layers) layer_offsets_.push_back(layer_offsets_.back() + l.sampling.pixel_count());
  kept_rows_ = setup_.kept_rows.empty() ? detail::all_pixels(setup_.retina) : setup_.kept_rows;
}

void ForwardModel::apply_channels(const float* x, float* y, int C) const {
  if (C == 1) return apply(x, y);
  const std::int64_t n = cols(), m = rows();
  std::vector<float> xc(static_cast<size_t>(n)), yc(static_cast<size_t>(m));
  for (int c = 0; c < C; ++c) {
    for (std::int64_t i = 0; i < n; ++i) xc[i] = x[i * C + c];
    apply(xc.data(), yc.data());
    for (std::int64_t r = 0; r < m; ++r) y[r * C + c] = yc[r];
  }
}

void ForwardModel::adjoint_channels(const float* y, float* x, int C) const {
  if (C == 1) return adjoint(y, x);
  const std::int64_t n = cols(), m = rows();
  std::vector<float> xc(static_cast<size_t>(n)), yc(static_cast<size_t>(m));
  for (int c = 0; c < C; ++c) {
    for (std::int64_t r = 0; r < m; ++r) yc[r] = y[r * C + c];
    adjoint(yc.data(), xc.data());
    for (std::int64_t i = 0; i < n; ++i) x[i * C + c] = xc[i];
  }
}

std::int64_t range_count(const std::vector<IndexRange>& ranges) {
  std::int64_t n = 0;
  for (const IndexRange& r : ranges) n += r.end - r.begin;
  return n;
}

Result<std::unique_ptr<ProblemBlock>> ForwardModel::make_block(const std::vector<IndexRange>& /*changed_rows*/) const {
  return Unsupported(name() + ": no block products (the footprints of its rows are not bounded here)");
}

// The generic block products: the whole products, kept where the block says. Correct for any model
// whose make_block is; a model that makes blocks overrides these to skip the rest.
void ForwardModel::apply_block(const ProblemBlock& block, const float* x, float* y, int C) const {
  std::vector<float> full(static_cast<size_t>(rows() * C));
  apply_channels(x, full.data(), C);
  for (const IndexRange& r : block.rows) std::copy(full.begin() + r.begin * C, full.begin() + r.end * C, y + r.begin * C);
}

void ForwardModel::adjoint_block(const ProblemBlock& block, const float* y, float* x, int C) const {
  std::vector<float> masked(static_cast<size_t>(rows() * C), 0.f);
  for (const IndexRange& r : block.rows) std::copy(y + r.begin * C, y + r.end * C, masked.begin() + r.begin * C);
  adjoint_channels(masked.data(), x, C);
}

std::vector<float> ForwardModel::row_sums() const {
  std::vector<float> ones(static_cast<size_t>(cols()), 1.f), out(static_cast<size_t>(rows()));
  apply(ones.data(), out.data());
  return out;
}

std::vector<float> ForwardModel::column_sums(const float* row_weights) const {
  std::vector<float> w, out(static_cast<size_t>(cols()));
  if (!row_weights) {
    w.assign(static_cast<size_t>(rows()), 1.f);
    row_weights = w.data();
  }
  adjoint(row_weights, out.data());
  return out;
}

namespace {

double now_s() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

// The plane maps of every view, per layer and pupil sample: layers[j].maps[s] for the samples of
// layer j (View::samples_of_layer), each of weight 1 / N_j.
//
// Why each layer may take its own samples: optics.md's retinal value of additive layers is
// r = sum_j P(a,k,j) l_j, where row P(a,k,j) is the mean over pupil samples of layer j's value
// where the sample's ray hits it: each term is its own estimate of the mean over the pupil disk,
// and nothing in optics.md ties the terms to one grid. A layer near the focus has a footprint of
// a pixel or less, which a few samples cover; the far layer's wide disk needs the fine grid.
struct LayerMaps {
  std::vector<PlaneMap> maps;
  float sample_weight = 1.f;
};
struct ViewMaps {
  std::vector<LayerMaps> layers;
  int max_samples = 0;  // the most samples of any layer
};

std::vector<ViewMaps> build_view_maps(const ModelSetup& s) {
  std::vector<ViewMaps> out;
  const size_t L = s.stack.layers.size();
  for (const View& v : s.views) {
    ViewMaps vm;
    vm.layers.resize(L);
    for (size_t j = 0; j < L; ++j) {
      const auto& samples = v.samples_of_layer(j);
      LayerMaps& lm = vm.layers[j];
      lm.sample_weight = 1.f / static_cast<float>(samples.size());
      for (const auto& smp : samples)
        lm.maps.push_back(detail::make_plane_map(v, smp, s.retina, s.stack.layers[j].depth_d, s.stack.layers[j].sampling));
      vm.max_samples = std::max(vm.max_samples, static_cast<int>(samples.size()));
    }
    out.push_back(std::move(vm));
  }
  return out;
}

// Scratch space for one thread building merged rows.
struct RowScratch {
  std::vector<BilinearTap> taps;
  std::vector<float> patch;
  std::vector<std::pair<std::int32_t, float>> loose;
};

// A run of consecutive layer pixels in one row of the matrix: columns col .. col + len - 1, its values
// consecutive in merged_row's value array. Footprints are small 2D patches, so a row is a few short
// runs; the precomputed rows store each run as one or more windows (append_windows below).
struct Run {
  std::int32_t col;
  std::int32_t len;
};

// Appends the merged taps (ascending column, duplicates summed) of one retinal pixel of one view.
void merged_row(const ModelSetup& setup, const std::vector<std::int64_t>& offsets, const ViewMaps& vm,
                std::int32_t pixel, RowScratch& sc, std::vector<Run>& runs, std::vector<float>& vals) {
  const int W = setup.retina.width;
  const double cr = pixel % W, rr = pixel / W;
  const size_t L = setup.stack.layers.size();
  for (size_t j = 0; j < L; ++j) {
    const auto& ls = setup.stack.layers[j].sampling;
    sc.taps.clear();
    int cmin = ls.width, cmax = -1, rmin = ls.height, rmax = -1;
    const LayerMaps& lm = vm.layers[j];
    for (const PlaneMap& pm : lm.maps) {
      double c, r;
      if (!pm.map(cr, rr, &c, &r)) continue;
      BilinearTap t = detail::bilinear_tap(c, r, ls.width, ls.height);
      if (t.index < 0) continue;
      sc.taps.push_back(t);
      const int tc = t.index % ls.width, trow = t.index / ls.width;
      cmin = std::min(cmin, tc), cmax = std::max(cmax, tc + (t.step_x ? 1 : 0));
      rmin = std::min(rmin, trow), rmax = std::max(rmax, trow + (t.step_y ? 1 : 0));
    }
    if (sc.taps.empty()) continue;
    const int pw = cmax - cmin + 1, ph = rmax - rmin + 1;
    const float w = lm.sample_weight;
    if (static_cast<std::int64_t>(pw) * ph <= 4096) {
      sc.patch.assign(static_cast<size_t>(pw) * ph, 0.f);
      for (const auto& t : sc.taps) {
        const int tc = t.index % ls.width - cmin, trow = t.index / ls.width - rmin;
        float* p = sc.patch.data() + trow * pw + tc;
        const int sx = t.step_x ? 1 : 0, sy = t.step_y ? pw : 0;
        p[0] += w * (1 - t.fx) * (1 - t.fy);
        p[sx] += w * t.fx * (1 - t.fy);
        p[sy] += w * (1 - t.fx) * t.fy;
        p[sy + sx] += w * t.fx * t.fy;
      }
      for (int r = 0; r < ph; ++r) {
        const float* row = sc.patch.data() + r * pw;
        int first = 0, last = pw - 1;
        while (first < pw && row[first] == 0.f) ++first;
        if (first == pw) continue;
        while (row[last] == 0.f) --last;
        runs.push_back({static_cast<std::int32_t>(offsets[j] + (rmin + r) * ls.width + cmin + first), last - first + 1});
        vals.insert(vals.end(), row + first, row + last + 1);
      }
    } else {  // a huge footprint (focus far from the layer): sort and merge instead
      sc.loose.clear();
      for (const auto& t : sc.taps) {
        const std::int32_t b = static_cast<std::int32_t>(offsets[j] + t.index);
        sc.loose.push_back({b, w * (1 - t.fx) * (1 - t.fy)});
        sc.loose.push_back({b + t.step_x, w * t.fx * (1 - t.fy)});
        sc.loose.push_back({b + t.step_y, w * (1 - t.fx) * t.fy});
        sc.loose.push_back({b + t.step_y + t.step_x, w * t.fx * t.fy});
      }
      std::sort(sc.loose.begin(), sc.loose.end(), [](auto& a, auto& b) { return a.first < b.first; });
      for (size_t i = 0; i < sc.loose.size();) {
        float acc = 0;
        size_t k = i;
        for (; k < sc.loose.size() && sc.loose[k].first == sc.loose[i].first; ++k) acc += sc.loose[k].second;
        if (acc != 0.f) {
          const std::int32_t col = sc.loose[i].first;
          if (!runs.empty() && runs.back().col + runs.back().len == col) ++runs.back().len;
          else runs.push_back({col, 1});
          vals.push_back(acc);
        }
        i = k;
      }
    }
  }
}

// The precomputed rows are stored as windows of kWindow consecutive columns: a row is a list of
// windows, each a first column and kWindow values (zero where the row has no tap). The merged runs
// of a footprint are 2 to 7 values long at the paper's sizes, so a window holds a whole run, and a
// product loads and multiplies whole vectors with no per-run length: no masks and no branches on the
// run's length, which cost more than the zeros' arithmetic (docs/PERFORMANCE.md, session 7). A
// longer run takes several windows; a window that would reach past the last column is moved back
// (its values shifted with it), so every load stays inside x.
constexpr int kWindow = 8;

// Appends the windows of one row's merged runs: their first columns to `starts`, kWindow values
// each to `vals` (n_cols >= kWindow).
void append_windows(const std::vector<Run>& runs, const std::vector<float>& run_vals, std::int64_t n_cols,
                    std::vector<std::int32_t>& starts, std::vector<float>& vals) {
  size_t v = 0;
  for (const Run& run : runs) {
    for (int off = 0; off < run.len; off += kWindow) {
      const int n = std::min(kWindow, run.len - off);
      const std::int64_t first = run.col + off;
      const std::int64_t start = std::min<std::int64_t>(first, n_cols - kWindow);
      const size_t base = vals.size();
      vals.resize(base + kWindow, 0.f);
      for (int i = 0; i < n; ++i) vals[base + static_cast<size_t>(first - start + i)] = run_vals[v + static_cast<size_t>(off + i)];
      starts.push_back(static_cast<std::int32_t>(start));
    }
    v += static_cast<size_t>(run.len);
  }
}

// Bytes per precomputed row, measured on a sample of rows of every view.
double mean_row_bytes(const ModelSetup& setup, const std::vector<ViewMaps>& maps, const std::vector<std::int32_t>& kept) {
  std::vector<std::int64_t> offsets{0};
  for (const auto& l : setup.stack.layers) offsets.push_back(offsets.back() + l.sampling.pixel_count());
  RowScratch sc;
  std::vector<Run> runs;
  std::vector<float> vals;
  std::int64_t rows = 0, windows = 0;
  const size_t probes = std::min<size_t>(kept.size(), 24);
  for (size_t v = 0; v < maps.size(); v += std::max<size_t>(1, maps.size() / 12)) {
    for (size_t i = 0; i < probes; ++i) {
      runs.clear();
      vals.clear();
      merged_row(setup, offsets, maps[v], kept[(i * 7919 + kept.size() / 2) % kept.size()], sc, runs, vals);
      for (const Run& r : runs) windows += (r.len + kWindow - 1) / kWindow;
      ++rows;
    }
  }
  // Bytes per row: the windows' values and first columns, and the row pointer.
  return rows ? (4.0 * (kWindow + 1) * static_cast<double>(windows)) / static_cast<double>(rows) + 8.0 : 0.0;
}

constexpr std::int64_t kBlockRows = 2048;

class ExactModel final : public ForwardModel {
 public:
  explicit ExactModel(ModelSetup setup) : ForwardModel(std::move(setup)) {
    const double t0 = now_s();
    maps_ = build_view_maps(setup_);
    const double bytes = mean_row_bytes(setup_, maps_, kept_rows_) * static_cast<double>(rows()) * 1.1;
    // Windows need kWindow columns; a smaller problem (tests) is traced matrix-free.
    if (setup_.precompute_budget_bytes > 0 && bytes <= static_cast<double>(setup_.precompute_budget_bytes) && cols() >= kWindow)
      precompute();
    setup_seconds_ = now_s() - t0;
  }
  std::string name() const override { return precomputed_ ? "exact (merged sparse rows, windows)" : "exact (matrix-free)"; }

  std::uint64_t memory_bytes() const override {
    std::uint64_t b = 0;
    for (const auto& blk : blocks_) b += blk.window_ptr.capacity() * 8 + blk.starts.capacity() * 4 + blk.val.capacity() * 4;
    for (const auto& m : maps_)
      for (const auto& lm : m.layers) b += lm.maps.capacity() * sizeof(PlaneMap);
    return b;
  }

  void apply(const float* x, float* y) const override {
    if (precomputed_) return apply_windows<1>(x, y);
    const std::int64_t nb = num_blocks();
#pragma omp parallel for schedule(dynamic) if (nb > 16)
    for (std::int64_t b = 0; b < nb; ++b) {
      const std::int64_t r0 = b * kBlockRows, r1 = std::min(rows(), r0 + kBlockRows);
      for (std::int64_t r = r0; r < r1; ++r) y[r] = free_row_apply(r, x);
    }
  }

  void adjoint(const float* y, float* x) const override {
    if (precomputed_) return adjoint_windows<1>(y, x);
    scatter_in_fixed_order(cols(), x, [&](std::int64_t b, float* local) {
      const std::int64_t r0 = b * kBlockRows, r1 = std::min(rows(), r0 + kBlockRows);
      for (std::int64_t r = r0; r < r1; ++r)
        if (y[r] != 0.f) free_row_adjoint(r, y[r], local);
    });
  }

  // x (n floats) = the sum of what scatter_block(b, local) adds for every block b of rows. Each
  // thread scatters a fixed range of blocks (static schedule) into its own zeroed copy, and the
  // copies are added in thread order afterwards: float addition is not associative, so this is
  // what makes the result identical run to run for a fixed thread count (a dynamic schedule or a
  // critical section adds in whatever order the threads finish).
  template <typename ScatterBlock>
  void scatter_in_fixed_order(std::int64_t n, float* x, ScatterBlock&& scatter_block) const {
    const std::int64_t nb = num_blocks();
    const int team = nb > 16 ? omp_get_max_threads() : 1;
    std::vector<std::vector<float>> partial(static_cast<size_t>(team));
#pragma omp parallel num_threads(team) if (team > 1)
    {
      std::vector<float>& local = partial[static_cast<size_t>(omp_get_thread_num())];
      local.assign(static_cast<size_t>(n), 0.f);
#pragma omp for schedule(static)
      for (std::int64_t b = 0; b < nb; ++b) scatter_block(b, local.data());
    }
#pragma omp parallel for schedule(static) if (n > 32768 && team > 1)
    for (std::int64_t i = 0; i < n; ++i) {
      float sum = 0.f;
      for (const std::vector<float>& p : partial)
        if (!p.empty()) sum += p[static_cast<size_t>(i)];
      x[i] = sum;
    }
  }

  // C channels in one pass over the precomputed windows: each value is loaded once for C products
  // (the windows are what the products stream from memory). The matrix-free path and C > 4 take
  // the per-channel default.
  void apply_channels(const float* x, float* y, int C) const override {
    if (C == 1) return apply(x, y);
    if (precomputed_ && C == 2) return apply_windows<2>(x, y);
    if (precomputed_ && C == 3) return apply_windows<3>(x, y);
    if (precomputed_ && C == 4) return apply_windows<4>(x, y);
    ForwardModel::apply_channels(x, y, C);
  }
  void adjoint_channels(const float* y, float* x, int C) const override {
    if (C == 1) return adjoint(y, x);
    if (precomputed_ && C == 2) return adjoint_windows<2>(y, x);
    if (precomputed_ && C == 3) return adjoint_windows<3>(y, x);
    if (precomputed_ && C == 4) return adjoint_windows<4>(y, x);
    ForwardModel::adjoint_channels(y, x, C);
  }

 private:
  struct Block {
    std::vector<std::int64_t> window_ptr;  // per row, into starts; window k's values: val[k kWindow ..]
    std::vector<std::int32_t> starts;      // the first column of each window
    std::vector<float> val;                // kWindow per window
  };

  std::int64_t num_blocks() const { return (rows() + kBlockRows - 1) / kBlockRows; }

  template <int C>
  void apply_windows(const float* x, float* y) const {
    const std::int64_t nb = num_blocks();
#pragma omp parallel for schedule(dynamic) if (nb > 16)
    for (std::int64_t b = 0; b < nb; ++b) {
      const std::int64_t r0 = b * kBlockRows, r1 = std::min(rows(), r0 + kBlockRows);
      const Block& blk = blocks_[b];
      for (std::int64_t r = r0; r < r1; ++r) {
        const std::int64_t k0 = blk.window_ptr[r - r0], k1 = blk.window_ptr[r - r0 + 1];
#ifdef __AVX2__
        if constexpr (C == 1 || C == 3) {
          row_apply_avx2<C>(blk, k0, k1, x, y + r * C);
          continue;
        }
#endif
        float acc[C] = {};
        for (std::int64_t k = k0; k < k1; ++k) {
          const float* v = blk.val.data() + k * kWindow;
          const float* xs = x + static_cast<std::int64_t>(blk.starts[k]) * C;
          for (int i = 0; i < kWindow; ++i)
            for (int c = 0; c < C; ++c) acc[c] += v[i] * xs[i * C + c];
        }
        for (int c = 0; c < C; ++c) y[r * C + c] = acc[c];
      }
    }
  }

  // adjoint() for C interleaved channels, in the fixed order.
  template <int C>
  void adjoint_windows(const float* y, float* x) const {
    scatter_in_fixed_order(cols() * C, x, [&](std::int64_t b, float* local) {
      const std::int64_t r0 = b * kBlockRows, r1 = std::min(rows(), r0 + kBlockRows);
      const Block& blk = blocks_[b];
      for (std::int64_t r = r0; r < r1; ++r) {
        float yr[C];
        bool any = false;
        for (int c = 0; c < C; ++c) yr[c] = y[r * C + c], any |= yr[c] != 0.f;
        if (!any) continue;
        const std::int64_t k0 = blk.window_ptr[r - r0], k1 = blk.window_ptr[r - r0 + 1];
#ifdef __AVX2__
        if constexpr (C == 1 || C == 3) {
          row_adjoint_avx2<C>(blk, k0, k1, yr, local);
          continue;
        }
#endif
        for (std::int64_t k = k0; k < k1; ++k) {
          const float* v = blk.val.data() + k * kWindow;
          float* xs = local + static_cast<std::int64_t>(blk.starts[k]) * C;
          for (int i = 0; i < kWindow; ++i)
            for (int c = 0; c < C; ++c) xs[i * C + c] += v[i] * yr[c];
        }
      }
    });
  }

#ifdef __AVX2__
  // A window of 8 values meets 8 C consecutive floats of x. C = 1: one vector. C = 3: 24 floats,
  // three vectors; the 8 values are widened to 24 (v0 v0 v0 v1 ...: three permutes), and element e
  // of the window is channel e mod 3, so the three vectors hold the channels in three fixed lane
  // patterns, one accumulator each, summed per channel at the row's end.
  static_assert(kWindow == 8, "the AVX2 kernels take a window as one vector of values");
  static __m256i widen3_index(int q) {
    static const std::int32_t idx[3][8] = {{0, 0, 0, 1, 1, 1, 2, 2}, {2, 3, 3, 3, 4, 4, 4, 5}, {5, 5, 6, 6, 6, 7, 7, 7}};
    __m256i i;
    std::memcpy(&i, idx[q], sizeof i);
    return i;
  }
  // Lane l of accumulator q holds channel (l + 2 q) mod 3.
  static int lane_channel(int q, int l) { return (l + 2 * q) % 3; }

  template <int C>
  void row_apply_avx2(const Block& blk, std::int64_t k0, std::int64_t k1, const float* x, float* yr) const {
    const float* v = blk.val.data();
    const std::int32_t* starts = blk.starts.data();
    if constexpr (C == 1) {
      __m256 acc = _mm256_setzero_ps();
      for (std::int64_t k = k0; k < k1; ++k)
        acc = _mm256_fmadd_ps(_mm256_loadu_ps(v + k * kWindow), _mm256_loadu_ps(x + starts[k]), acc);
      float lanes[8];
      _mm256_storeu_ps(lanes, acc);
      float sum = 0.f;
      for (int l = 0; l < 8; ++l) sum += lanes[l];
      yr[0] = sum;
    } else {
      const __m256i i0 = widen3_index(0), i1 = widen3_index(1), i2 = widen3_index(2);
      __m256 a0 = _mm256_setzero_ps(), a1 = _mm256_setzero_ps(), a2 = _mm256_setzero_ps();
      for (std::int64_t k = k0; k < k1; ++k) {
        const __m256 vv = _mm256_loadu_ps(v + k * kWindow);
        const float* xs = x + static_cast<std::int64_t>(starts[k]) * 3;
        a0 = _mm256_fmadd_ps(_mm256_permutevar8x32_ps(vv, i0), _mm256_loadu_ps(xs), a0);
        a1 = _mm256_fmadd_ps(_mm256_permutevar8x32_ps(vv, i1), _mm256_loadu_ps(xs + 8), a1);
        a2 = _mm256_fmadd_ps(_mm256_permutevar8x32_ps(vv, i2), _mm256_loadu_ps(xs + 16), a2);
      }
      float lanes[3][8];
      _mm256_storeu_ps(lanes[0], a0);
      _mm256_storeu_ps(lanes[1], a1);
      _mm256_storeu_ps(lanes[2], a2);
      float sum[3] = {0.f, 0.f, 0.f};
      for (int q = 0; q < 3; ++q)
        for (int l = 0; l < 8; ++l) sum[lane_channel(q, l)] += lanes[q][l];
      yr[0] = sum[0], yr[1] = sum[1], yr[2] = sum[2];
    }
  }

  // x[(start + i) C + c] += v_i y_c, whole vectors: the window's zeros add nothing.
  template <int C>
  static void row_adjoint_avx2(const Block& blk, std::int64_t k0, std::int64_t k1, const float* yr, float* x) {
    const float* v = blk.val.data();
    const std::int32_t* starts = blk.starts.data();
    if constexpr (C == 1) {
      const __m256 y = _mm256_set1_ps(yr[0]);
      for (std::int64_t k = k0; k < k1; ++k) {
        float* xs = x + starts[k];
        _mm256_storeu_ps(xs, _mm256_fmadd_ps(_mm256_loadu_ps(v + k * kWindow), y, _mm256_loadu_ps(xs)));
      }
    } else {
      const __m256i i0 = widen3_index(0), i1 = widen3_index(1), i2 = widen3_index(2);
      const __m256 y0 = _mm256_setr_ps(yr[0], yr[1], yr[2], yr[0], yr[1], yr[2], yr[0], yr[1]);
      const __m256 y1 = _mm256_setr_ps(yr[2], yr[0], yr[1], yr[2], yr[0], yr[1], yr[2], yr[0]);
      const __m256 y2 = _mm256_setr_ps(yr[1], yr[2], yr[0], yr[1], yr[2], yr[0], yr[1], yr[2]);
      for (std::int64_t k = k0; k < k1; ++k) {
        const __m256 vv = _mm256_loadu_ps(v + k * kWindow);
        float* xs = x + static_cast<std::int64_t>(starts[k]) * 3;
        _mm256_storeu_ps(xs, _mm256_fmadd_ps(_mm256_permutevar8x32_ps(vv, i0), y0, _mm256_loadu_ps(xs)));
        _mm256_storeu_ps(xs + 8, _mm256_fmadd_ps(_mm256_permutevar8x32_ps(vv, i1), y1, _mm256_loadu_ps(xs + 8)));
        _mm256_storeu_ps(xs + 16, _mm256_fmadd_ps(_mm256_permutevar8x32_ps(vv, i2), y2, _mm256_loadu_ps(xs + 16)));
      }
    }
  }
#endif

  void precompute() {
    const std::int64_t nb = num_blocks();
    blocks_.resize(static_cast<size_t>(nb));
#pragma omp parallel if (nb > 16)
    {
      RowScratch sc;
      std::vector<Run> runs;
      std::vector<float> run_vals;
#pragma omp for schedule(dynamic)
      for (std::int64_t b = 0; b < nb; ++b) {
        Block& blk = blocks_[b];
        const std::int64_t r0 = b * kBlockRows, r1 = std::min(rows(), r0 + kBlockRows);
        blk.window_ptr.reserve(static_cast<size_t>(r1 - r0 + 1));
        blk.window_ptr.push_back(0);
        for (std::int64_t r = r0; r < r1; ++r) {
          const int view = static_cast<int>(r / rows_per_view());
          runs.clear();
          run_vals.clear();
          merged_row(setup_, layer_offsets_, maps_[view], kept_rows_[r % rows_per_view()], sc, runs, run_vals);
          append_windows(runs, run_vals, cols(), blk.starts, blk.val);
          blk.window_ptr.push_back(static_cast<std::int64_t>(blk.starts.size()));
        }
        blk.starts.shrink_to_fit();
        blk.val.shrink_to_fit();
      }
    }
    precomputed_ = true;
  }

  template <typename Fn>
  void for_each_tap(std::int64_t r, Fn&& fn) const {
    const int view = static_cast<int>(r / rows_per_view());
    const std::int32_t pixel = kept_rows_[r % rows_per_view()];
    const ViewMaps& vm = maps_[view];
    const int W = setup_.retina.width;
    const double cr = pixel % W, rr = pixel / W;
    const size_t L = setup_.stack.layers.size();
    // Sample by sample, the layers of each (the order of the one-sampling model, whose bits a view
    // without per-layer samples keeps); a layer with fewer samples drops out after its last.
    for (int s = 0; s < vm.max_samples; ++s)
      for (size_t j = 0; j < L; ++j) {
        const LayerMaps& lm = vm.layers[j];
        if (s >= static_cast<int>(lm.maps.size())) continue;
        const auto& ls = setup_.stack.layers[j].sampling;
        double c, rw;
        if (!lm.maps[static_cast<size_t>(s)].map(cr, rr, &c, &rw)) continue;
        const BilinearTap t = detail::bilinear_tap(c, rw, ls.width, ls.height);
        if (t.index >= 0) fn(layer_offsets_[j], t, lm.sample_weight);
      }
  }
  float free_row_apply(std::int64_t r, const float* x) const {
    float acc = 0;
    for_each_tap(r, [&](std::int64_t off, const BilinearTap& t, float w) { acc += w * detail::sample_bilinear(x + off, t); });
    return acc;
  }
  void free_row_adjoint(std::int64_t r, float v, float* x) const {
    for_each_tap(r, [&](std::int64_t off, const BilinearTap& t, float w) { detail::splat_bilinear(x + off, t, w * v); });
  }

  std::vector<ViewMaps> maps_;
  std::vector<Block> blocks_;
  bool precomputed_ = false;
};

#ifdef __AVX__
// Eight floats in a register (GCC/Clang vector extension), for the blur's and the warp's inner
// loops; without AVX (not the default target) the scalar loops compute the same sums.
typedef float Vec8 __attribute__((vector_size(32)));
inline Vec8 load8(const float* p) {
  Vec8 v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
inline void store8(float* p, Vec8 v) { std::memcpy(p, &v, sizeof v); }
inline Vec8 broadcast8(float w) { return Vec8{} + w; }
#endif

// The fast model: B_{j,g} = K_{j,g} * x_j (a disk blur, the pupil samples' footprint at gaze 0,
// per layer and focus group), then per view and layer a bilinear warp of B along the chief ray
// (pupil centre sample; exact for that ray). Adjoint: splat, then correlate with the flipped kernel.
//
// Where the time goes and why it is laid out so (docs/PERFORMANCE.md, "Fast model kernels"):
// - A view's kept rows (the fovea under step weights) read a small part of each blurred layer, so
//   the blur is computed only on the layer pixels some tap of the focus group reads (`touched`, one
//   column span per layer row), as direct sums of the kernel's non-zero weights, 32 columns at a
//   time in registers; kernels with many non-zeros go to cv::filter2D (DFT) on the whole layer
//   instead. The adjoint's splat images are zero outside the same spans, so its correlation runs
//   only where P^T y can be non-zero (`adjoint_out_`).
// - The chief ray's map does not depend on the focus, so the views of one gaze (a "family", one
//   view per focus) share their warp taps: stored once, loaded once for all of them.
// - Warp taps are stored as three arrays (index, fx, fy: 12 bytes per tap instead of the 20 of a
//   BilinearTap; the neighbour steps are the layer's), and a tap that leaves the panel points at a
//   zero pixel past the end of the blurred image instead of taking a branch; the warp samples 8
//   taps at a time (AVX2 gathers).
// - The apply blurs a run of warp items' layer rows just before the run's warps read them, on the
//   run's thread (apply_over), and the adjoint correlates a layer row as soon as its splats are
//   done (adjoint_in_runs), so that the products read what they just wrote from the core's cache.
// - Buffers live in a scratch pool reused across calls; each call runs one OpenMP region.
// Every output element is computed by one thread in a fixed order, so results do not depend on the
// thread count or the schedule.
class FastModel final : public ForwardModel {
 public:
  explicit FastModel(ModelSetup setup) : ForwardModel(std::move(setup)) {
    const double t0 = now_s();
    const size_t L = setup_.stack.layers.size();
    // Focus groups: views sharing focus and every layer's pupil samples share the blur kernels.
    auto same_samples = [](const std::vector<optics::PupilSample>& a, const std::vector<optics::PupilSample>& b) {
      return a.size() == b.size() && std::equal(a.begin(), a.end(), b.begin(), [](auto& p, auto& q) { return p.sx == q.sx && p.sy == q.sy; });
    };
    for (const View& v : setup_.views) {
      int g = -1;
      for (size_t k = 0; k < group_views_.size(); ++k) {
        const View& o = setup_.views[group_views_[k]];
        bool same = o.focus_d == v.focus_d;
        for (size_t j = 0; j < L && same; ++j) same = same_samples(o.samples_of_layer(j), v.samples_of_layer(j));
        if (same) {
          g = static_cast<int>(k);
          break;
        }
      }
      if (g < 0) {
        g = static_cast<int>(group_views_.size());
        group_views_.push_back(static_cast<int>(&v - setup_.views.data()));
      }
      view_group_.push_back(g);
    }
    for (size_t j = 0; j < L; ++j) {
      const auto& ls = setup_.stack.layers[j].sampling;
      LayerGeometry lg;
      lg.width = ls.width;
      lg.height = ls.height;
      lg.step_x = ls.width > 1 ? 1 : 0;
      lg.step_y = ls.height > 1 ? ls.width : 0;
      lg.zero_index = ls.width * ls.height;
      layers_.push_back(lg);
    }
    // Each (group, layer) kernel is the footprint of that layer's samples.
    for (int rep : group_views_)
      for (size_t j = 0; j < L; ++j) {
        View layer_view = setup_.views[rep];
        layer_view.samples = layer_view.samples_of_layer(j);
        layer_view.layer_samples.clear();
        kernels_.push_back(make_kernel(detail::disk_blur_kernel(layer_view, setup_.stack.layers[j])));
      }
    build_taps();
    build_spans();
    setup_seconds_ = now_s() - t0;
  }

  std::string name() const override { return "fast (disk blur + chief-ray homography)"; }

  std::uint64_t memory_bytes() const override {
    std::uint64_t b = tap_index_.capacity() * 4 + tap_fx_.capacity() * 4 + tap_fy_.capacity() * 4;
    for (const auto& k : kernels_) b += k.dense.total() * 4 + k.taps.capacity() * sizeof(KernelTap);
    for (const auto& s : touched_) b += s.capacity() * sizeof(RowSpan);
    for (const auto& s : adjoint_out_) b += s.capacity() * sizeof(RowSpan);
    // One scratch set (blurred layers and splat images per focus group).
    return b + static_cast<std::uint64_t>(group_views_.size()) * cols() * 4 * 2;
  }

  void apply(const float* x, float* y) const override { apply_impl(x, y, 1); }
  void adjoint(const float* y, float* x) const override { adjoint_impl(y, x, 1); }
  // C channels in one pass: every tap, span and kernel weight is loaded once for C values; the
  // blur runs over interleaved rows (a row of W pixels is W * C floats, kernel offsets times C).
  void apply_channels(const float* x, float* y, int C) const override {
    if (C > kMaxBatchChannels) return ForwardModel::apply_channels(x, y, C);
    apply_impl(x, y, C);
  }
  void adjoint_channels(const float* y, float* x, int C) const override {
    if (C > kMaxBatchChannels) return ForwardModel::adjoint_channels(y, x, C);
    adjoint_impl(y, x, C);
  }

 private:
  // apply/adjoint over C interleaved channels (C = 1: the single-channel products).
  void apply_impl(const float* x, float* y, int C) const { apply_over(x, y, C, nullptr); }
  void adjoint_impl(const float* y, float* x, int C) const { adjoint_over(y, x, C, nullptr); }

  struct FastBlock;  // below, with the other work types
  struct FloatImage;
  struct ProductPlan;
  struct RowSpan;
  struct Scratch;

 public:
  Result<std::unique_ptr<ProblemBlock>> make_block(const std::vector<IndexRange>& changed) const override {
    for (const FastKernel& k : kernels_)
      if (!k.direct)
        return Unsupported("fast model: a focus kernel of " + std::to_string(k.taps.size()) +
                           " weights goes through cv::filter2D over the whole layer; no block products");
    const std::int64_t L = num_layers(), R = rows_per_view();
    const size_t F = families_.size(), G = group_views_.size();
    std::int64_t last = 0;
    for (const IndexRange& c : changed) {
      if (c.begin < last || c.end < c.begin || c.end > rows())
        return InvalidArgument("make_block: changed rows must be ascending, disjoint ranges inside [0, " + std::to_string(rows()) +
                               "); got [" + std::to_string(c.begin) + ", " + std::to_string(c.end) + ")");
      last = c.end;
    }
    std::vector<int> family_of(static_cast<size_t>(num_views()));
    for (size_t f = 0; f < F; ++f)
      for (int v : families_[f]) family_of[static_cast<size_t>(v)] = static_cast<int>(f);
    // How far a kernel reaches from its centre, per layer (over every focus group).
    std::vector<int> reach(static_cast<size_t>(L), 0);
    for (size_t t = 0; t < G * static_cast<size_t>(L); ++t)
      for (const KernelTap& kt : kernels_[t].taps)
        reach[t % L] = std::max({reach[t % L], std::abs(kt.dr), std::abs(kt.dc)});
    // 1. The columns: every layer pixel a changed row sees (its bilinear pixels, grown by the reach).
    // A tap's bilinear pixels are index, + step_x, + step_y and + both in the layer's row-major
    // image (a continuous W x H mask), and bilinear_tap keeps them inside it: the tap marks its
    // first pixel, and one dilation grows the mark by the other three and the reach at once (a mark
    // at t makes columns t - reach .. t + reach + 1 in each direction; on a one-pixel-wide or -high
    // layer the extra one falls outside the image).
    std::vector<cv::Mat> columns(static_cast<size_t>(L)), seers(static_cast<size_t>(L));
    for (std::int64_t j = 0; j < L; ++j) columns[j] = cv::Mat::zeros(layers_[j].height, layers_[j].width, CV_8UC1);
#pragma omp parallel for schedule(static) if (L > 1)
    for (std::int64_t j = 0; j < L; ++j) {
      const LayerGeometry& lg = layers_[j];
      std::uint8_t* m = columns[j].ptr<std::uint8_t>();
      for (const IndexRange& c : changed)
        for (std::int64_t g = c.begin; g < c.end;) {  // view by view: rows g0..g1 of view v
          const std::int64_t v = g / R, g1 = std::min(c.end, (v + 1) * R);
          // Row g of the problem is row g - v R of the view, whose taps are its family's.
          const std::int32_t* taps = tap_index_.data() + (static_cast<std::int64_t>(family_of[static_cast<size_t>(v)]) * L + j) * R - v * R;
          for (; g < g1; ++g) {
            const std::int32_t i = taps[g];
            if (i != lg.zero_index) m[i] = 1;
          }
        }
      const int k = 2 * reach[j] + 2;
      const cv::Mat box = cv::Mat::ones(k, k, CV_8UC1);
      cv::dilate(columns[j], columns[j], box, cv::Point(reach[j] + 1, reach[j] + 1));
      // A row sees a column when one of its bilinear pixels lies within the reach of it: seers marks
      // the first pixels of such taps (a column at c makes seers c - reach - 1 .. c + reach).
      cv::dilate(columns[j], seers[j], box, cv::Point(reach[j], reach[j]));
    }
    // 2. The rows: per family, every row one of whose bilinear pixels is a seer on some layer.
    auto blk = std::make_unique<FastBlock>();
    blk->owner = this;
    blk->family_rows.resize(F);
    // In pieces of rows, so that the threads share the families evenly; a family's runs are its
    // pieces' runs in order, joined where they meet.
    const std::int64_t pieces_per_family = (R + kRowPiece - 1) / kRowPiece;
    std::vector<std::vector<IndexRange>> piece_runs(F * static_cast<size_t>(pieces_per_family));
#pragma omp parallel for schedule(dynamic) if (R * static_cast<std::int64_t>(F) > 32768)
    for (std::int64_t p = 0; p < static_cast<std::int64_t>(piece_runs.size()); ++p) {
      const std::int64_t f = p / pieces_per_family, r0 = (p % pieces_per_family) * kRowPiece, r1 = std::min(R, r0 + kRowPiece);
      std::vector<IndexRange>& runs = piece_runs[static_cast<size_t>(p)];
      for (std::int64_t r = r0; r < r1; ++r) {
        bool sees = false;
        for (std::int64_t j = 0; j < L && !sees; ++j) {
          const std::int32_t i = tap_index_[(f * L + j) * R + r];
          sees = i != layers_[j].zero_index && seers[j].data[i];
        }
        if (!sees) continue;
        if (!runs.empty() && runs.back().end == r) ++runs.back().end;
        else runs.push_back({r, r + 1});
      }
    }
    for (size_t p = 0; p < piece_runs.size(); ++p) {
      std::vector<IndexRange>& runs = blk->family_rows[p / static_cast<size_t>(pieces_per_family)];
      for (const IndexRange& run : piece_runs[p]) {
        if (!runs.empty() && runs.back().end == run.begin) runs.back().end = run.end;
        else runs.push_back(run);
      }
    }
    // 3. What the rows' warps read, per (group, layer): the families' taps, into the groups of their views.
    blk->read.assign(G * L, {});
    for (size_t t = 0; t < G * L; ++t) blk->read[t].assign(static_cast<size_t>(layers_[t % L].height), RowSpan{});
    // Per (family, layer), side by side: the layer pixels its rows' taps read (a tap reads its pixel,
    // the right neighbour and the two below), then into the groups of the family's views, in order.
    std::vector<std::vector<RowSpan>> family_reads(F * static_cast<size_t>(L));
#pragma omp parallel for schedule(dynamic) if (R * static_cast<std::int64_t>(F) > 32768)
    for (std::int64_t t = 0; t < static_cast<std::int64_t>(F) * L; ++t) {
      const std::int64_t f = t / L, j = t % L;
      const LayerGeometry& lg = layers_[static_cast<size_t>(j)];
      std::vector<RowSpan>& fam = family_reads[static_cast<size_t>(t)];
      fam.assign(static_cast<size_t>(lg.height), RowSpan{});
      const std::int32_t* taps = tap_index_.data() + (f * L + j) * R;
      const int dx = lg.step_x ? 1 : 0;
      for (const IndexRange& run : blk->family_rows[static_cast<size_t>(f)])
        for (std::int64_t r = run.begin; r < run.end; ++r) {
          const std::int32_t i = taps[r];
          if (i == lg.zero_index) continue;
          const int row = i / lg.width, col = i - row * lg.width;
          fam[static_cast<size_t>(row)].widen(col, col + dx);
          if (lg.step_y) fam[static_cast<size_t>(row) + 1].widen(col, col + dx);
        }
    }
    for (size_t f = 0; f < F; ++f)
      for (std::int64_t j = 0; j < L; ++j) {
        const std::vector<RowSpan>& fam = family_reads[f * static_cast<size_t>(L) + static_cast<size_t>(j)];
        for (int v : families_[f]) {
          std::vector<RowSpan>& sp = blk->read[static_cast<size_t>(view_group_[v] * L + j)];
          for (size_t row = 0; row < fam.size(); ++row)
            if (fam[row].lo <= fam[row].hi) sp[row].widen(fam[row].lo, fam[row].hi);
        }
      }
    // 4. The splat images' cleared region (the reads of every group), per layer, and where each
    // group's correlation reaches.
    blk->cleared.resize(static_cast<size_t>(L));
    blk->group_out.resize(G * L);
    for (std::int64_t j = 0; j < L; ++j) {
      const LayerGeometry& lg = layers_[j];
      std::vector<RowSpan>& reads = blk->cleared[static_cast<size_t>(j)];
      reads.assign(static_cast<size_t>(lg.height), RowSpan{});
      for (size_t g = 0; g < G; ++g)
        for (int row = 0; row < lg.height; ++row) {
          const RowSpan s = blk->read[g * L + j][static_cast<size_t>(row)];
          if (s.lo <= s.hi) reads[static_cast<size_t>(row)].widen(s.lo, s.hi);
        }
      // Each group's own output: where its flipped kernel reaches its reads (as adjoint_out_ for the
      // full product), so a focus with a small kernel does not correlate the whole union.
      for (size_t g = 0; g < G; ++g) {
        const size_t t = g * L + j;
        std::vector<RowSpan>& go = blk->group_out[t];
        go.assign(static_cast<size_t>(lg.height), RowSpan{});
        for (int row = 0; row < lg.height; ++row)
          for (const KernelTap& kt : kernels_[t].flipped) {
            const int sr = row + kt.dr;
            if (sr < 0 || sr >= lg.height) continue;
            const RowSpan rs = blk->read[t][static_cast<size_t>(sr)];
            const int lo = std::max(0, rs.lo - kt.dc), hi = std::min(lg.width - 1, rs.hi - kt.dc);
            if (rs.lo <= rs.hi && lo <= hi) go[static_cast<size_t>(row)].widen(lo, hi);
          }
      }
    }
    // The blur's own items: only the apply of a model with a filter2D kernel blurs before it warps.
    for (size_t t = 0; t < G * L && !all_direct_; ++t)
      for (int row = 0; row < layers_[t % L].height; ++row)
        if (blk->read[t][static_cast<size_t>(row)].lo <= blk->read[t][static_cast<size_t>(row)].hi)
          blk->blur_items.push_back({static_cast<int>(t), row});
    for (size_t f = 0; f < F; ++f)
      for (const IndexRange& run : blk->family_rows[f])
        for (std::int64_t r0 = run.begin, r1 = 0; r0 < run.end; r0 = r1) {  // cut at the bands of kWarpBlock rows
          r1 = std::min(run.end, (r0 / kWarpBlock + 1) * kWarpBlock);
          blk->warp_items.push_back({static_cast<int>(f), r0, r1});
        }
    blk->product_plan = make_product_plan(blk->warp_items);
    // 5. What the block says of itself: its rows of y, view after view, and its columns of x.
    for (int v = 0; v < num_views(); ++v)
      for (const IndexRange& run : blk->family_rows[static_cast<size_t>(family_of[static_cast<size_t>(v)])])
        blk->rows.push_back({view_offset(v) + run.begin, view_offset(v) + run.end});
    blk->kept_rows_total = blk->row_count();
    blk->column_runs.resize(static_cast<size_t>(L));
    blk->column_runs_from.resize(static_cast<size_t>(L));
    for (std::int64_t j = 0; j < L; ++j) {
      mask_runs(columns[j], &blk->column_runs[static_cast<size_t>(j)], &blk->column_runs_from[static_cast<size_t>(j)]);
      // The block's columns as ranges of x, and the correlation's items, from the column runs.
      const std::vector<RowSpan>& runs = blk->column_runs[static_cast<size_t>(j)];
      const std::vector<std::int32_t>& from = blk->column_runs_from[static_cast<size_t>(j)];
      for (int row = 0; row < layers_[j].height; ++row) {
        const std::int64_t base = layer_offset(static_cast<int>(j)) + static_cast<std::int64_t>(row) * layers_[j].width;
        for (std::int32_t k = from[static_cast<size_t>(row)]; k < from[static_cast<size_t>(row) + 1]; ++k) {
          const std::int64_t lo = base + runs[static_cast<size_t>(k)].lo, hi = base + runs[static_cast<size_t>(k)].hi + 1;
          if (!blk->columns.empty() && blk->columns.back().end == lo) blk->columns.back().end = hi;
          else blk->columns.push_back({lo, hi});
        }
        // The correlation's items: the layer rows that hold block columns.
        if (from[static_cast<size_t>(row) + 1] > from[static_cast<size_t>(row)]) blk->out_items.push_back({static_cast<int>(j), row});
      }
    }
    return std::unique_ptr<ProblemBlock>(std::move(blk));
  }
  void apply_block(const ProblemBlock& block, const float* x, float* y, int C) const override {
    const auto* b = dynamic_cast<const FastBlock*>(&block);
    if (!b || b->owner != this || C > kMaxBatchChannels) return ForwardModel::apply_block(block, x, y, C);
    apply_over(x, y, C, b);
  }
  void adjoint_block(const ProblemBlock& block, const float* y, float* x, int C) const override {
    const auto* b = dynamic_cast<const FastBlock*>(&block);
    if (!b || b->owner != this || C > kMaxBatchChannels) return ForwardModel::adjoint_block(block, y, x, C);
    adjoint_over(y, x, C, b);
  }

 private:
  // The products over the whole problem (blk null) or a block of it.
  //
  // y = P x (on a block's rows, with blk). Each unit of parallel work is a run of warp items in the
  // plan's order (ProductPlan): its thread blurs the layer rows the run reads, into its own images, just
  // before the run's warps read them. Why: the warps' gathers then find the blurred pixels in the
  // core's cache. Blurring every row first and warping after (still done where a kernel goes
  // through filter2D) left 3 to 30 MB of blurred images for the warps to fetch from a shared cache
  // and memory: on this project's hosts a dependent load takes 150 ns through 16 MiB (`fro bench`'s
  // host probe) against 18 ns through 2 MiB (docs/PERFORMANCE.md, "Session 14"). The rows at the edges of the runs are blurred twice, by the two
  // runs; each blurred value is the same correlation whichever thread computes it, so y keeps its
  // bits for any thread count.
  void apply_over(const float* x, float* y, int C, const FastBlock* blk) const {
    if (all_direct_) {
      apply_in_runs(x, y, C, blk ? blk->product_plan : product_plan_, blk ? blk->read : touched_,
                    (blk ? blk->kept_rows_total : rows()) > 32768, blk != nullptr);
      return;
    }
    const std::int64_t L = num_layers();
    ScratchLease lease(*this, C);
    Scratch& sc = lease.get();
    const std::vector<WorkItem>& blur_items = blk ? blk->blur_items : apply_items_;
    const std::vector<std::vector<RowSpan>>& spans = blk ? blk->read : touched_;
    const std::vector<WarpItem>& warps = blk ? blk->warp_items : warp_items_;
    const std::int64_t items = static_cast<std::int64_t>(blur_items.size());
    const std::int64_t warp_items = static_cast<std::int64_t>(warps.size());
#pragma omp parallel if ((blk ? blk->kept_rows_total : rows()) > 32768)
    {
      // 1. The blurred layers, only where the warps read them.
#pragma omp for schedule(dynamic, 4)
      for (std::int64_t i = 0; i < items; ++i) {
        const WorkItem& w = blur_items[static_cast<size_t>(i)];
        const size_t j = static_cast<size_t>(w.target) % static_cast<size_t>(L);
        const float* src = x + layer_offset(static_cast<int>(j)) * C;
        float* out = sc.blurred[static_cast<size_t>(w.target)].data();
        if (w.row < 0) blur_whole(src, out, layers_[j], kernels_[static_cast<size_t>(w.target)], false, C);
        else correlate_span(src, layers_[j], kernels_[static_cast<size_t>(w.target)].taps, w.row,
                            spans[static_cast<size_t>(w.target)][static_cast<size_t>(w.row)],
                            out + static_cast<std::int64_t>(w.row) * layers_[j].width * C, false, C);
      }
      // 2. The warps, per tap family and block of rows: each tap is loaded once for all the views
      // that share it (one per focus), and each view reads its group's blurred layers.
#pragma omp for schedule(dynamic)
      for (std::int64_t i = 0; i < warp_items; ++i) {
        const WarpItem& w = warps[static_cast<size_t>(i)];
        warp_family(static_cast<size_t>(w.family), w.r0, w.r1, sc.blurred.data(), C, y);
      }
    }
  }

  void apply_in_runs(const float* x, float* y, int C, const ProductPlan& plan, const std::vector<std::vector<RowSpan>>& spans,
                     bool parallel, bool block) const {
    const std::int64_t L = num_layers();
    const size_t G = group_views_.size(), n = plan.items.size();
    ScratchLease lease(*this, C);
    Scratch& sc = lease.get();
    const int threads = parallel ? omp_get_max_threads() : 1;
    while (static_cast<int>(sc.thread_blurred.size()) < threads - 1) sc.thread_blurred.push_back(make_blurred_images(C));
    // Runs of about equal rows, two per thread for the full products (the dynamic schedule evens
    // out a slow core). A block's products take one run per thread, cut where a band of rows
    // starts. Why: each run blurs every layer row it reads into its thread's own images, so the
    // runs on both sides of a cut blur the rows near it. Four runs cut anywhere blurred 1.07-1.44x
    // a realtime block's read spans, four cut at bands 1.07-1.12x; one run per thread cut at bands
    // ran the realtime frames 1.018-1.056x faster. The offline case's full products ran 0.94-1.14x
    // (median 0.97) with one run per thread, so they keep two (docs/PERFORMANCE.md, session 17).
    std::int64_t total = 0;
    for (const WarpItem& w : plan.items) total += w.r1 - w.r0;
    const std::int64_t per_thread = block ? 1 : 2;
    const std::int64_t runs = parallel ? std::max<std::int64_t>(1, std::min<std::int64_t>(per_thread * threads, static_cast<std::int64_t>(n))) : 1;
    std::vector<size_t> run_begin{0};
    std::int64_t rows_so_far = 0;
    bool cut_due = false;
    for (size_t i = 0; i < n; ++i) {
      rows_so_far += plan.items[i].r1 - plan.items[i].r0;
      if (static_cast<std::int64_t>(run_begin.size()) < runs && rows_so_far * runs >= total * static_cast<std::int64_t>(run_begin.size()))
        cut_due = true;
      if (cut_due && i + 1 < n && (!block || plan.items[i + 1].r0 / kWarpBlock != plan.items[i].r0 / kWarpBlock)) {
        run_begin.push_back(i + 1);
        cut_due = false;
      }
    }
    run_begin.push_back(n);
    const std::int64_t n_runs = static_cast<std::int64_t>(run_begin.size()) - 1;
#pragma omp parallel for schedule(dynamic) if (parallel)
    for (std::int64_t u = 0; u < n_runs; ++u) {
      const int thread = omp_get_thread_num();
      std::vector<FloatImage>& images = thread == 0 ? sc.blurred : sc.thread_blurred[static_cast<size_t>(thread - 1)];
      const size_t b = run_begin[static_cast<size_t>(u)], e = run_begin[static_cast<size_t>(u) + 1];
      // Per layer, the last row blurred so far: the run starts above the first row it reads.
      std::vector<int> last_done(static_cast<size_t>(L));
      for (std::int64_t j = 0; j < L; ++j) {
        int first = layers_[static_cast<size_t>(j)].height;
        for (size_t i = b; i < e; ++i) first = std::min(first, plan.first_row[i * L + j]);
        last_done[j] = first - 1;
      }
      for (size_t i = b; i < e; ++i) {
        for (std::int64_t j = 0; j < L; ++j) {
          const LayerGeometry& lg = layers_[static_cast<size_t>(j)];
          const float* src = x + layer_offset(static_cast<int>(j)) * C;
          while (last_done[j] < plan.last_row[i * L + j]) {
            const int row = ++last_done[j];
            for (size_t g = 0; g < G; ++g) {
              const size_t t = g * static_cast<size_t>(L) + static_cast<size_t>(j);
              const RowSpan span = spans[t][static_cast<size_t>(row)];
              if (span.lo <= span.hi)
                correlate_span(src, lg, kernels_[t].taps, row, span, images[t].data() + static_cast<std::int64_t>(row) * lg.width * C, false, C);
            }
          }
        }
        warp_family(static_cast<size_t>(plan.items[i].family), plan.items[i].r0, plan.items[i].r1, images.data(), C, y);
      }
    }
  }

  // Rows [r0, r1) of every view of family f: y = the sum over layers of the warped blurred layers.
  void warp_family(size_t f, std::int64_t r0, std::int64_t r1, const FloatImage* blurred, int C, float* y) const {
    const std::int64_t L = num_layers(), R = rows_per_view();
    const std::vector<int>& fam = families_[f];
    if (C != 1) {
      for (int v : fam) warp_view_channels(f, v, blurred, r0, r1, C, y);
      return;
    }
    if (L <= kMaxFusedLayers && fam.size() <= kMaxFusedViews) {
      // Each row's taps are loaded once for every view of the family and every layer.
      const float* imgs[kMaxFusedViews][kMaxFusedLayers];
      float* ys[kMaxFusedViews];
      const std::int32_t* idx[kMaxFusedLayers];
      const float *fxs[kMaxFusedLayers], *fys[kMaxFusedLayers];
      std::int32_t sx[kMaxFusedLayers], sy[kMaxFusedLayers];
      for (std::int64_t j = 0; j < L; ++j) {
        const std::int64_t base = (static_cast<std::int64_t>(f) * L + j) * R;
        idx[j] = tap_index_.data() + base, fxs[j] = tap_fx_.data() + base, fys[j] = tap_fy_.data() + base;
        sx[j] = layers_[static_cast<size_t>(j)].step_x, sy[j] = layers_[static_cast<size_t>(j)].step_y;
      }
      const size_t nv = fam.size();
      for (size_t k = 0; k < nv; ++k) {
        ys[k] = y + view_offset(fam[k]);
        for (std::int64_t j = 0; j < L; ++j) imgs[k][j] = blurred[static_cast<size_t>(view_group_[fam[k]] * L + j)].data();
      }
      // View by view over a block of rows whose taps stay in L1: the layers of a view fused.
      for (size_t k = 0; k < nv; ++k) {
        float* yk = ys[k];
        if (L == 2) {
          const float *b0 = imgs[k][0], *b1 = imgs[k][1];
          std::int64_t r = r0;
#ifdef __AVX2__
          for (; r + 8 <= r1; r += 8)
            store8(yk + r, sample8(b0, idx[0] + r, sx[0], sy[0], fxs[0] + r, fys[0] + r) +
                               sample8(b1, idx[1] + r, sx[1], sy[1], fxs[1] + r, fys[1] + r));
#endif
          for (; r < r1; ++r)
            yk[r] = sample(b0, idx[0][r], sx[0], sy[0], fxs[0][r], fys[0][r]) + sample(b1, idx[1][r], sx[1], sy[1], fxs[1][r], fys[1][r]);
        } else {
          for (std::int64_t r = r0; r < r1; ++r) {
            // y = 0 + s_0 + s_1 + ...: the first layer assigns.
            float acc = sample(imgs[k][0], idx[0][r], sx[0], sy[0], fxs[0][r], fys[0][r]);
            for (std::int64_t j = 1; j < L; ++j) acc += sample(imgs[k][j], idx[j][r], sx[j], sy[j], fxs[j][r], fys[j][r]);
            yk[r] = acc;
          }
        }
      }
      return;
    }
    for (int v : fam) {
      float* yv = y + view_offset(v);
      for (std::int64_t j = 0; j < L; ++j) {
        const LayerGeometry& lg = layers_[static_cast<size_t>(j)];
        const float* img = blurred[static_cast<size_t>(view_group_[v] * L + j)].data();
        const std::int64_t base = (static_cast<std::int64_t>(f) * L + j) * R;
        const std::int32_t* idx = tap_index_.data() + base;
        const float* fx = tap_fx_.data() + base;
        const float* fy = tap_fy_.data() + base;
        const std::int32_t sx = lg.step_x, sy = lg.step_y;
        if (j == 0) {
          for (std::int64_t r = r0; r < r1; ++r) yv[r] = sample(img, idx[r], sx, sy, fx[r], fy[r]);
        } else {
          for (std::int64_t r = r0; r < r1; ++r) yv[r] += sample(img, idx[r], sx, sy, fx[r], fy[r]);
        }
      }
    }
  }

  // Splats rows [r0, r1) of the views of family f whose focus group lies in [g0, g1) into their
  // (group, layer j) images: rows in order, and the views of a row in family order.
  void splat_family(size_t f, std::int64_t j, std::int64_t g0, std::int64_t g1, std::int64_t r0, std::int64_t r1, Scratch& sc,
                    const float* y, int C) const {
    const std::int64_t L = num_layers(), R = rows_per_view(), n = r1 - r0;
    const LayerGeometry& lg = layers_[static_cast<size_t>(j)];
    const std::int32_t sx = lg.step_x, sy = lg.step_y;
    const std::int64_t base = (static_cast<std::int64_t>(f) * L + j) * R + r0;
    const std::int32_t* idx = tap_index_.data() + base;
    const float* fx = tap_fx_.data() + base;
    const float* fy = tap_fy_.data() + base;
    if (C != 1) {
#ifdef __AVX2__
      if (C == 3 && sx == 1 && families_[f].size() <= kMaxFusedViews) {
        float* ims[kMaxFusedViews];
        const float* yvs[kMaxFusedViews];
        size_t nv = 0;
        for (int v : families_[f]) {
          const std::int64_t g = view_group_[v];
          if (g >= g0 && g < g1) ims[nv] = sc.acc[static_cast<size_t>(g * L + j)].data(), yvs[nv] = y + (view_offset(v) + r0) * 3, ++nv;
        }
        splat_family3(ims, yvs, nv, idx, fx, fy, n, sy);
        return;
      }
#endif
      for (int v : families_[f]) {
        const std::int64_t g = view_group_[v];
        if (g < g0 || g >= g1) continue;
        float* im = sc.acc[static_cast<size_t>(g * L + j)].data();
        const float* yv = y + (view_offset(v) + r0) * C;
        if (C == 3) splat_view_channels<3>(im, idx, fx, fy, n, sx, sy, yv);
        else if (C == 2) splat_view_channels<2>(im, idx, fx, fy, n, sx, sy, yv);
        else splat_view_channels<4>(im, idx, fx, fy, n, sx, sy, yv);
      }
      return;
    }
    // The family's views of these groups: each row's tap and weights are computed once for all of them.
    float* ims[kMaxFusedViews];
    const float* yvs[kMaxFusedViews];
    size_t nv = 0;
    for (int v : families_[f]) {
      const std::int64_t g = view_group_[v];
      if (g < g0 || g >= g1) continue;
      float* im = sc.acc[static_cast<size_t>(g * L + j)].data();
      const float* yv = y + view_offset(v) + r0;
      if (families_[f].size() > kMaxFusedViews) {
        for (std::int64_t r = 0; r < n; ++r) splat(im, idx[r], sx, sy, fx[r], fy[r], yv[r]);
      } else {
        ims[nv] = im, yvs[nv] = yv, ++nv;
      }
    }
    for (std::int64_t r = 0; nv > 0 && r < n; ++r) {
      const std::int32_t i = idx[r];
      const float tx = fx[r], ty = fy[r];
      const auto [w00, w01, w10, w11] = bilinear_weights(tx, ty);
      for (size_t k = 0; k < nv; ++k) splat_weighted(ims[k] + i, sx, sy, w00, w01, w10, w11, yvs[k][r]);
    }
  }

  void adjoint_over(const float* y, float* x, int C, const FastBlock* blk) const {
    const std::int64_t L = num_layers(), G = static_cast<std::int64_t>(group_views_.size());
    ScratchLease lease(*this, C);
    Scratch& sc = lease.get();
    prepare_adjoint(sc);
    // Splat targets: a layer and a range of focus groups, at least as many targets as threads. Each
    // image (group, layer) is written by one thread, in the plan's order (bands of rows, then
    // families, then rows; a row's views in family order), whatever the split.
    const bool parallel = (blk ? blk->kept_rows_total : rows()) > 32768;
    const std::int64_t threads = parallel ? omp_get_max_threads() : 1;
    const std::int64_t chunks = std::clamp<std::int64_t>((threads + L - 1) / L, 1, G);
    const std::int64_t targets = L * chunks;
    if (all_direct_ && chunks == 1) {
      adjoint_in_runs(y, x, C, blk, sc, parallel);
      return;
    }
    const ProductPlan& plan = blk ? blk->product_plan : product_plan_;
    const std::vector<WorkItem>& out_items = blk ? blk->out_items : adjoint_items_;
    const std::int64_t items = static_cast<std::int64_t>(out_items.size());
#pragma omp parallel if (parallel)
    {
      // 1. Splat.
#pragma omp for schedule(dynamic)
      for (std::int64_t t = 0; t < targets; ++t) {
        const std::int64_t j = t / chunks, chunk = t % chunks;
        const std::int64_t g0 = chunk * G / chunks, g1 = (chunk + 1) * G / chunks;
        const LayerGeometry& lg = layers_[static_cast<size_t>(j)];
        for (std::int64_t g = g0; g < g1; ++g) {
          const size_t img = static_cast<size_t>(g * L + j);
          float* a = sc.acc[img].data();
          if (kernels_[img].direct) {
            // Only the touched spans can receive a splat; the correlation reads only those (a block:
            // where its rows splat; FastBlock says why that is enough).
            const auto& spans = blk ? blk->cleared[static_cast<size_t>(j)] : touched_[img];
            for (int r = 0; r < lg.height; ++r)
              if (spans[r].lo <= spans[r].hi)
                std::fill(a + (static_cast<std::int64_t>(r) * lg.width + spans[r].lo) * C,
                          a + (static_cast<std::int64_t>(r) * lg.width + spans[r].hi + 1) * C, 0.f);
          } else {
            std::fill(a, a + scratch_image_floats(lg, C), 0.f);
          }
        }
        // In the plan's order (band of rows, then family), as adjoint_in_runs: the same bits.
        for (const WarpItem& it : plan.items) splat_family(static_cast<size_t>(it.family), j, g0, g1, it.r0, it.r1, sc, y, C);
        for (std::int64_t g = g0; g < g1; ++g) {
          const size_t img = static_cast<size_t>(g * L + j);
          if (!kernels_[img].direct) blur_whole(sc.acc[img].data(), sc.corr[img].data(), lg, kernels_[img], true, C);
        }
      }
      // 2. x_j = sum over groups, in group order, of the splat image correlated with the flipped kernel.
#pragma omp for schedule(dynamic, 4)
      for (std::int64_t i = 0; i < items; ++i) {
        const WorkItem& w = out_items[static_cast<size_t>(i)];
        correlate_adjoint_row(static_cast<size_t>(w.target), w.row, sc, x, C, blk);
      }
    }
  }

  // Row `row` of layer j of x = P^T y from the splat images (a block: on its output span only).
  void correlate_adjoint_row(size_t j, int row, const Scratch& sc, float* x, int C, const FastBlock* blk) const {
    const std::int64_t L = num_layers(), G = static_cast<std::int64_t>(group_views_.size());
    const LayerGeometry& lg = layers_[j];
    const std::int64_t row_len = static_cast<std::int64_t>(lg.width) * C;
    float* xr = x + layer_offset(static_cast<int>(j)) * C + static_cast<std::int64_t>(row) * row_len;
    if (blk) {
      // Only the block's columns (x elsewhere is left undefined): the group's output span cut to
      // each of the row's runs of block columns. Why: the output spans are what the reads reach,
      // about a quarter more pixels than the block's columns. Where a group's output and the full
      // product's differ, that group adds exactly 0 (only the block's rows splat within its reach
      // of a block column), and each pixel sums its taps in the same order whatever span holds it
      // (correlate_span), so the columns get the full product's bits.
      const std::int32_t r0 = blk->column_runs_from[j][static_cast<size_t>(row)], r1 = blk->column_runs_from[j][static_cast<size_t>(row) + 1];
      const RowSpan* runs = blk->column_runs[j].data();
      for (std::int32_t k = r0; k < r1; ++k)
        std::fill(xr + static_cast<std::int64_t>(runs[k].lo) * C, xr + static_cast<std::int64_t>(runs[k].hi + 1) * C, 0.f);
      for (std::int64_t g = 0; g < G; ++g) {
        const size_t t = static_cast<size_t>(g * L) + j;
        const RowSpan gs = blk->group_out[t][static_cast<size_t>(row)];
        if (gs.lo > gs.hi) continue;
        for (std::int32_t k = r0; k < r1; ++k) {
          const RowSpan cut{std::max(gs.lo, runs[k].lo), std::min(gs.hi, runs[k].hi)};
          if (cut.lo <= cut.hi) correlate_span(sc.acc[t].data(), lg, kernels_[t].flipped, row, cut, xr, true, C);
        }
      }
      return;
    }
    std::fill(xr, xr + row_len, 0.f);
    for (std::int64_t g = 0; g < G; ++g) {
      const size_t t = static_cast<size_t>(g * L) + j;
      const FastKernel& k = kernels_[t];
      if (k.direct) {
        const RowSpan span = adjoint_out_[t][static_cast<size_t>(row)];
        if (span.lo <= span.hi) correlate_span(sc.acc[t].data(), lg, k.flipped, row, span, xr, true, C);
      } else {
        const float* c = sc.corr[t].data() + static_cast<std::int64_t>(row) * row_len;
#pragma omp simd
        for (std::int64_t e = 0; e < row_len; ++e) xr[e] += c[e];
      }
    }
  }

  // The adjoint when each thread takes whole layers (every focus group of one): the thread zeroes
  // the splat images' rows just before the first splat into them, splats the plan's items in
  // order, and correlates each row of the layer as soon as no later item can splat within the
  // kernels' reach of it. Why: the correlation then reads splat images the thread has just
  // written, from its cache (apply_over says why that matters on this project's hosts). The splat
  // order is the plan's, as in the two-pass path, so both give the same bits.
  void adjoint_in_runs(const float* y, float* x, int C, const FastBlock* blk, Scratch& sc, bool parallel) const {
    const std::int64_t L = num_layers(), G = static_cast<std::int64_t>(group_views_.size());
    const ProductPlan& plan = blk ? blk->product_plan : product_plan_;
    const size_t n = plan.items.size();
#pragma omp parallel for schedule(dynamic) if (parallel)
    for (std::int64_t j = 0; j < L; ++j) {
      const LayerGeometry& lg = layers_[static_cast<size_t>(j)];
      // How far a correlation reaches up or down, over the groups' kernels.
      int reach = 0;
      for (std::int64_t g = 0; g < G; ++g)
        for (const KernelTap& kt : kernels_[static_cast<size_t>(g * L + j)].flipped) reach = std::max(reach, std::abs(kt.dr));
      // The lowest first row of the items from i on.
      std::vector<int> first_from(n + 1, lg.height + reach + 1);
      for (size_t i = n; i-- > 0;) first_from[i] = std::min(first_from[i + 1], plan.first_row[i * L + j]);
      int zeroed = first_from[0] - 1;  // rows above the first row any item splats never receive one
      int next = 0;                    // the next row to correlate
      for (size_t i = 0; i < n; ++i) {
        for (; zeroed < plan.last_row[i * L + j];) {
          const int r = ++zeroed;
          for (std::int64_t g = 0; g < G; ++g) {
            const size_t img = static_cast<size_t>(g * L + j);
            const RowSpan span = (blk ? blk->cleared[static_cast<size_t>(j)] : touched_[img])[static_cast<size_t>(r)];
            if (span.lo <= span.hi)
              std::fill(sc.acc[img].data() + (static_cast<std::int64_t>(r) * lg.width + span.lo) * C,
                        sc.acc[img].data() + (static_cast<std::int64_t>(r) * lg.width + span.hi + 1) * C, 0.f);
          }
        }
        splat_family(static_cast<size_t>(plan.items[i].family), j, 0, G, plan.items[i].r0, plan.items[i].r1, sc, y, C);
        // Rows up to first_from[i + 1] - reach - 1 read only rows no later item splats.
        for (; next < lg.height && next + reach < first_from[i + 1]; ++next) correlate_adjoint_row(static_cast<size_t>(j), next, sc, x, C, blk);
      }
      for (; next < lg.height; ++next) correlate_adjoint_row(static_cast<size_t>(j), next, sc, x, C, blk);
    }
  }
  static constexpr std::int64_t kWarpBlock = 1024;  // rows per unit of warp work (their taps fit in L1)
  static constexpr std::int64_t kRowPiece = 8192;   // make_block's rows per unit of parallel work
  // Batched products take up to this many channels (cv::filter2D's interleaved images); more go
  // through the per-channel default.
  static constexpr int kMaxBatchChannels = 4;
  // The fused warp loops hold a family's views and a view's layers in small arrays.
  static constexpr size_t kMaxFusedViews = 16;
  static constexpr std::int64_t kMaxFusedLayers = 4;

  struct LayerGeometry {
    int width = 0, height = 0;
    std::int32_t step_x = 0, step_y = 0;  // the bilinear neighbours (0 for one-pixel-wide/high layers)
    std::int32_t zero_index = 0;          // a pixel past the image that reads 0 with its neighbours
    size_t padded() const { return static_cast<size_t>(width) * height + static_cast<size_t>(width) + 2; }
  };
  struct KernelTap {
    int dr, dc;  // offset of the source pixel from the output pixel (correlation)
    float w;
  };
  struct FastKernel {
    cv::Mat dense;                // the kernel, for cv::filter2D
    std::vector<KernelTap> taps;     // its non-zero weights, row-major
    std::vector<KernelTap> flipped;  // the same, point-reflected: the adjoint's correlation
    bool direct = true;           // direct sparse accumulation on the touched spans, else filter2D
  };
  struct RowSpan {
    int lo = 1, hi = 0;  // inclusive columns; lo > hi: empty
    void widen(int l, int h) {  // to hold [l, h] too (l <= h)
      if (lo > hi) lo = l, hi = h;
      else lo = std::min(lo, l), hi = std::max(hi, h);
    }
  };
  // A 0/1 mask's runs of 1s, row by row: row r's are (*runs)[(*from)[r], (*from)[r + 1]), found a
  // run at a time (the block's masks are mostly long runs of 0 or 1).
  static void mask_runs(const cv::Mat& mask, std::vector<RowSpan>* runs, std::vector<std::int32_t>* from) {
    runs->clear();
    from->assign(static_cast<size_t>(mask.rows) + 1, 0);
    for (int row = 0; row < mask.rows; ++row) {
      const std::uint8_t *m = mask.ptr<std::uint8_t>(row), *end = m + mask.cols;
      for (const std::uint8_t* a = std::find(m, end, std::uint8_t{1}); a != end;) {
        const std::uint8_t* b = std::find(a, end, std::uint8_t{0});
        runs->push_back({static_cast<int>(a - m), static_cast<int>(b - m) - 1});
        a = std::find(b, end, std::uint8_t{1});
      }
      (*from)[static_cast<size_t>(row) + 1] = static_cast<std::int32_t>(runs->size());
    }
  }
  // One unit of parallel work: apply: a target (group * L + layer) and a row of it, or row -1 for
  // the whole layer through filter2D; adjoint: a layer (target = layer) and a row of it.
  struct WorkItem {
    int target, row;
  };
  // One unit of warp work: rows [r0, r1) of every view of a family.
  struct WarpItem {
    int family;
    std::int64_t r0, r1;
  };
  // The warp items in the products' order (bands of kWarpBlock rows, then families, then rows) and
  // the layer rows each one reads: what apply_over needs to blur the rows a run of items reads just
  // before they read them, and adjoint_in_runs to know when a row has had all its splats.
  struct ProductPlan {
    std::vector<WarpItem> items;
    std::vector<int> first_row, last_row;  // [item * L + layer]; first > last: the item reads none
  };
  // The fast model's block (make_block below): its rows per family, and what their products read
  // and write. Each piece is the full model's, restricted: the blur on the layer pixels the block's
  // taps read, the warps and splats of its rows, the adjoint's correlation where it can reach the
  // block's columns.
  struct FastBlock final : ProblemBlock {
    std::vector<std::vector<IndexRange>> family_rows;  // [family]: runs of rows r < R, for every view of it
    std::vector<std::vector<RowSpan>> read;            // [group * L + layer][layer row]: what the warps read
    // [layer][layer row]: the splat images cleared before the splat (the reads of every group: where
    // the block's rows splat). A block column's correlation reads only pixels that the block's rows
    // alone splat (a row that splats within the reach of a column sees it, so it is in the block):
    // what other rows left in the images elsewhere never reaches the block's columns.
    std::vector<std::vector<RowSpan>> cleared;
    std::vector<std::vector<RowSpan>> group_out;  // [group * L + layer][layer row]: where the group's correlation reaches its reads
    // [layer]: the block's columns as runs of one layer row, row by row: row r's are
    // column_runs[column_runs_from[r], column_runs_from[r + 1]). The adjoint correlates only these,
    // each cut to the group's output span, and out_items are the rows that hold some.
    std::vector<std::vector<RowSpan>> column_runs;
    std::vector<std::vector<std::int32_t>> column_runs_from;
    std::vector<WorkItem> blur_items, out_items;
    std::vector<WarpItem> warp_items;
    ProductPlan product_plan;
    std::int64_t kept_rows_total = 0;  // rows of y in the block
    const FastModel* owner = nullptr;   // the model whose taps and spans these are
  };
  // A float image left uninitialised: the blurred layers are written on their touched spans before
  // any warp reads them (the spans hold every bilinear neighbour a tap reads), so only the padding
  // past the image, the zero pixel, is cleared. Why: a stream's fast targets build a model per
  // changed plane and gaze every frame, and zeroing its blurred images took about a quarter of
  // the targets' time.
  struct FloatImage {
    std::unique_ptr<float[]> values;
    float* data() { return values.get(); }
    const float* data() const { return values.get(); }
  };
  // An image that starts all zero, from calloc: fresh pages come from the OS already zero, so only
  // the pages a product writes or reads are ever mapped. Why: the splat images are zero outside
  // the touched spans, which the adjoint clears itself; zero-filling all of them made the first
  // adjoint of a solve take 80 ms instead of 6 (offline case, 3 channels: 29.5 MB written by one
  // thread, every page a fault on this VM).
  struct ZeroImage {
    struct Free {
      void operator()(float* p) const { std::free(p); }
    };
    std::unique_ptr<float, Free> values;
    void allocate(size_t floats) {
      values.reset(static_cast<float*>(std::calloc(floats, sizeof(float))));
      if (!values) throw std::bad_alloc();
    }
    float* data() { return values.get(); }
    const float* data() const { return values.get(); }
  };
  struct Scratch {
    int channels = 1;                  // interleaved channels of every image
    std::vector<FloatImage> blurred;   // [group * L + layer]: thread 0's blurred layers
    // Every other thread's own blurred layers ([thread - 1][group * L + layer]), made by the first
    // parallel apply: each thread blurs the rows its own warps read.
    std::vector<std::vector<FloatImage>> thread_blurred;
    // The adjoint's splat images (zero outside the touched spans) and whole-layer correlations,
    // made by the first adjoint: a model that only applies (the fast targets) never needs them.
    bool adjoint_ready = false;
    std::vector<ZeroImage> acc;
    std::vector<std::vector<float>> corr;
  };
  // Borrows a scratch set for one call (calls from several threads each get their own).
  class ScratchLease {
   public:
    ScratchLease(const FastModel& m, int channels) : m_(m) {
      {
        std::lock_guard<std::mutex> lock(m_.pool_mutex_);
        for (size_t i = m_.pool_.size(); i-- > 0;)
          if (m_.pool_[i]->channels == channels) {
            s_ = std::move(m_.pool_[i]);
            m_.pool_.erase(m_.pool_.begin() + static_cast<std::ptrdiff_t>(i));
            break;
          }
      }
      if (!s_) s_ = m_.make_scratch(channels);
    }
    ~ScratchLease() {
      std::lock_guard<std::mutex> lock(m_.pool_mutex_);
      m_.pool_.push_back(std::move(s_));
    }
    ScratchLease(const ScratchLease&) = delete;
    ScratchLease& operator=(const ScratchLease&) = delete;
    Scratch& get() { return *s_; }

   private:
    const FastModel& m_;
    std::unique_ptr<Scratch> s_;
  };

  static FastKernel make_kernel(const detail::DiskKernel& dk) {
    FastKernel k;
    k.dense = cv::Mat(dk.size, dk.size, CV_32FC1);
    std::copy(dk.weights.begin(), dk.weights.end(), k.dense.ptr<float>());
    const int h = dk.half();
    for (int r = 0; r < dk.size; ++r)
      for (int c = 0; c < dk.size; ++c) {
        const float w = dk.weights[static_cast<size_t>(r) * dk.size + c];
        if (w != 0.f) k.taps.push_back({r - h, c - h, w}), k.flipped.push_back({h - r, h - c, w});
      }
    k.direct = k.taps.size() <= detail::kFastModelMaxDirectTaps;
    return k;
  }

  // The chief ray of each view onto each layer, for every kept row. Its map depends on the view's
  // pupil and rotation only, not on the focus (the centre sample's offset f s is zero): views of one
  // gaze share their taps, a "family".
  void build_taps() {
    const size_t L = layers_.size();
    const std::int64_t R = rows_per_view();
    std::vector<std::vector<PlaneMap>> family_maps;
    auto same = [](const PlaneMap& a, const PlaneMap& b) {
      return a.in_front == b.in_front && std::equal(a.a, a.a + 3, b.a) && std::equal(a.b, a.b + 3, b.b) &&
             std::equal(a.c, a.c + 3, b.c);
    };
    for (int v = 0; v < num_views(); ++v) {
      std::vector<PlaneMap> maps;
      for (size_t j = 0; j < L; ++j)
        maps.push_back(detail::make_plane_map(setup_.views[v], {0, 0}, setup_.retina, setup_.stack.layers[j].depth_d,
                                              setup_.stack.layers[j].sampling));
      size_t f = 0;
      while (f < family_maps.size() && !std::equal(maps.begin(), maps.end(), family_maps[f].begin(), same)) ++f;
      if (f == family_maps.size()) {
        family_maps.push_back(maps);
        families_.emplace_back();
      }
      families_[f].push_back(v);
    }
    const size_t n = static_cast<size_t>(R) * families_.size() * L;
    tap_index_.resize(n);
    tap_fx_.resize(n);
    tap_fy_.resize(n);
    for (size_t f = 0; f < families_.size(); ++f) {
      for (size_t j = 0; j < L; ++j) {
        const auto& ls = setup_.stack.layers[j].sampling;
        const PlaneMap& pm = family_maps[f][j];
        const size_t base = (f * L + j) * static_cast<size_t>(R);
        const std::int32_t zero = layers_[j].zero_index;
#pragma omp parallel for if (R > 32768)
        for (std::int64_t r = 0; r < R; ++r) {
          const std::int32_t p = kept_rows_[r];
          double c, rw;
          const BilinearTap t = pm.map(p % setup_.retina.width, p / setup_.retina.width, &c, &rw)
                                    ? detail::bilinear_tap(c, rw, ls.width, ls.height)
                                    : BilinearTap{};
          const size_t i = base + static_cast<size_t>(r);
          tap_index_[i] = t.index >= 0 ? t.index : zero;
          tap_fx_[i] = t.index >= 0 ? t.fx : 0.f;
          tap_fy_[i] = t.index >= 0 ? t.fy : 0.f;
        }
      }
    }
  }

  // The layer pixels each (group, layer) warp reads, and what that makes of the blur's work.
  void build_spans() {
    const size_t L = layers_.size(), G = group_views_.size();
    const std::int64_t R = rows_per_view();
    touched_.assign(G * L, {});
    for (size_t t = 0; t < G * L; ++t) touched_[t].assign(static_cast<size_t>(layers_[t % L].height), RowSpan{});
    // A family's taps touch the same spans in each of its focus groups: they are found once per
    // family, then widen each group's. Within a run of taps on one pixel row the span grows in
    // registers and is written when the row changes. (The stream's fast targets build a model per
    // changed plane and gaze every frame; span updates per tap and group, each waiting on the last
    // one's store, were 5 % of the realtime case.)
    std::vector<RowSpan> family_spans;
    for (size_t f = 0; f < families_.size(); ++f)
      for (size_t j = 0; j < L; ++j) {
        const LayerGeometry& lg = layers_[j];
        const std::int32_t* idx = tap_index_.data() + (f * L + j) * static_cast<size_t>(R);
        family_spans.assign(static_cast<size_t>(lg.height), RowSpan{});
        const int dx = lg.step_x ? 1 : 0, dy = lg.step_y ? 1 : 0;
        std::int32_t row = -1, row_begin = 0;  // the pixel row of the run, and its first index
        int lo = 0, hi = -1;                   // the run's columns
        auto flush = [&] {
          if (row < 0) return;
          family_spans[static_cast<size_t>(row)].widen(lo, hi + dx);
          family_spans[static_cast<size_t>(row + dy)].widen(lo, hi + dx);
        };
        for (std::int64_t r = 0; r < R; ++r) {
          const std::int32_t i = idx[r];
          if (i == lg.zero_index) continue;
          if (row < 0 || i < row_begin || i >= row_begin + lg.width) {
            flush();
            row = i / lg.width, row_begin = row * lg.width;
            lo = hi = i - row_begin;
            continue;
          }
          const int col = i - row_begin;
          lo = std::min(lo, col), hi = std::max(hi, col);
        }
        flush();
        std::vector<char> seen(G, 0);
        for (int v : families_[f]) {
          const size_t g = static_cast<size_t>(view_group_[v]);
          if (seen[g]) continue;
          seen[g] = 1;
          std::vector<RowSpan>& sp = touched_[g * L + j];
          for (size_t k = 0; k < family_spans.size(); ++k)
            if (family_spans[k].lo <= family_spans[k].hi) sp[k].widen(family_spans[k].lo, family_spans[k].hi);
        }
      }
    // Where the adjoint's correlation out(r, c) = sum_k w acc(r + dr', c + dc') (flipped offsets) can
    // be non-zero: acc is zero outside the touched spans, so within their hull shifted by each offset.
    adjoint_out_.assign(G * L, {});
    for (size_t t = 0; t < G * L; ++t) {
      const LayerGeometry& lg = layers_[t % L];
      const std::vector<RowSpan>& sp = touched_[t];
      std::vector<RowSpan>& out = adjoint_out_[t];
      out.assign(static_cast<size_t>(lg.height), RowSpan{});
      if (!kernels_[t].direct) continue;
      for (int r = 0; r < lg.height; ++r) {
        RowSpan& o = out[static_cast<size_t>(r)];
        for (const KernelTap& kt : kernels_[t].flipped) {
          const int sr = r + kt.dr;
          if (sr < 0 || sr >= lg.height) continue;
          const RowSpan s = sp[static_cast<size_t>(sr)];
          const int lo = std::max(0, s.lo - kt.dc), hi = std::min(lg.width - 1, s.hi - kt.dc);
          if (s.lo > s.hi || lo > hi) continue;
          o.widen(lo, hi);
        }
      }
    }
    // Work lists. Whole-layer filter2D items first, so the dynamic schedule spreads the rows after them.
    // The blur's own items only where the apply blurs before it warps (a filter2D kernel).
    all_direct_ = std::all_of(kernels_.begin(), kernels_.end(), [](const FastKernel& k) { return k.direct; });
    apply_items_.clear();
    for (size_t t = 0; t < G * L && !all_direct_; ++t)
      if (!kernels_[t].direct) apply_items_.push_back({static_cast<int>(t), -1});
    for (size_t t = 0; t < G * L && !all_direct_; ++t) {
      if (!kernels_[t].direct) continue;
      for (int r = 0; r < layers_[t % L].height; ++r)
        if (touched_[t][static_cast<size_t>(r)].lo <= touched_[t][static_cast<size_t>(r)].hi) apply_items_.push_back({static_cast<int>(t), r});
    }
    adjoint_items_.clear();
    for (size_t j = 0; j < L; ++j)
      for (int r = 0; r < layers_[j].height; ++r) adjoint_items_.push_back({static_cast<int>(j), r});
    warp_items_.clear();
    for (size_t f = 0; f < families_.size(); ++f)
      for (std::int64_t r0 = 0; r0 < R; r0 += kWarpBlock) warp_items_.push_back({static_cast<int>(f), r0, std::min(R, r0 + kWarpBlock)});
    product_plan_ = make_product_plan(warp_items_);
  }

  ProductPlan make_product_plan(const std::vector<WarpItem>& items) const {
    const std::int64_t L = num_layers(), R = rows_per_view();
    ProductPlan plan;
    plan.items = items;
    // Bands of kWarpBlock rows (the items never cross one), then families, then rows: an order that
    // does not depend on how a block's runs are cut, so that a pixel of a block's splat images adds
    // its rows' values in the full product's order.
    std::sort(plan.items.begin(), plan.items.end(), [](const WarpItem& a, const WarpItem& b) {
      const std::int64_t ba = a.r0 / kWarpBlock, bb = b.r0 / kWarpBlock;
      return ba != bb ? ba < bb : a.family != b.family ? a.family < b.family : a.r0 < b.r0;
    });
    const size_t n = plan.items.size();
    plan.first_row.assign(n * static_cast<size_t>(L), 0);
    plan.last_row.assign(n * static_cast<size_t>(L), -1);
    // A tap's top row is its index / width, which grows with the index: the item's lowest and
    // highest indices give its first and last rows (the bilinear neighbour is the next row). Why
    // not a division per row: a stream's block makes its plan every frame, and that took 0.25 ms.
    for (size_t i = 0; i < n; ++i)
      for (std::int64_t j = 0; j < L; ++j) {
        const LayerGeometry& lg = layers_[static_cast<size_t>(j)];
        const std::int32_t* idx = tap_index_.data() + (static_cast<std::int64_t>(plan.items[i].family) * L + j) * R;
        std::int32_t lo = lg.zero_index, hi = -1;  // the zero pixel's index is past every real one
        for (std::int64_t r = plan.items[i].r0; r < plan.items[i].r1; ++r) {
          const std::int32_t at = idx[r];
          lo = std::min(lo, at);
          hi = std::max(hi, at == lg.zero_index ? -1 : at);
        }
        if (hi >= 0) plan.first_row[i * L + j] = lo / lg.width, plan.last_row[i * L + j] = hi / lg.width + (lg.step_y ? 1 : 0);
        else plan.first_row[i * L + j] = lg.height, plan.last_row[i * L + j] = -1;
      }
    return plan;
  }

  std::unique_ptr<Scratch> make_scratch(int C) const {
    auto s = std::make_unique<Scratch>();
    s->channels = C;
    s->blurred = make_blurred_images(C);
    return s;
  }
  // One set of blurred layers: uninitialised but for the zero pixel's padding (FloatImage).
  std::vector<FloatImage> make_blurred_images(int C) const {
    const size_t L = layers_.size(), G = group_views_.size();
    std::vector<FloatImage> images(G * L);
    for (size_t t = 0; t < G * L; ++t) {
      const LayerGeometry& lg = layers_[t % L];
      const size_t image = static_cast<size_t>(lg.width) * lg.height * C;
      images[t].values.reset(new float[scratch_image_floats(lg, C)]);
      std::fill(images[t].data() + image, images[t].data() + scratch_image_floats(lg, C), 0.f);
    }
    return images;
  }
  void prepare_adjoint(Scratch& s) const {
    if (s.adjoint_ready) return;
    const size_t L = layers_.size(), G = group_views_.size();
    s.acc.resize(G * L);
    s.corr.resize(G * L);
    for (size_t t = 0; t < G * L; ++t) {
      const LayerGeometry& lg = layers_[t % L];
      s.acc[t].allocate(scratch_image_floats(lg, s.channels));
      if (!kernels_[t].direct) s.corr[t].assign(static_cast<size_t>(lg.width) * lg.height * s.channels, 0.f);
    }
    s.adjoint_ready = true;
  }
  // Floats of a scratch image: the layer, the zero pixel's padding past W*H, and for C > 1 a
  // vector's width past that, where the 3-channel warp's 4-float loads end.
  static size_t scratch_image_floats(const LayerGeometry& lg, int C) { return lg.padded() * C + (C > 1 ? 4 : 0); }

  // The multiply-adds are written out as std::fma, the operation of the vector paths (sample8,
  // sample3), so that a row gets the same bits whichever path computes it at any optimisation
  // level: gcc fuses a * b + c by itself only from -O2 on (the sanitizer builds at -O1 showed it).
  static float sample(const float* img, std::int32_t index, std::int32_t sx, std::int32_t sy, float fx, float fy) {
    const float* p = img + index;
    const float top = std::fma(fx, p[sx] - p[0], p[0]);
    const float bot = std::fma(fx, p[sy + sx] - p[sy], p[sy]);
    return std::fma(fy, bot - top, top);
  }
#ifdef __AVX2__
  // sample() for 8 consecutive taps, with the same operations (fused multiply-adds) lane by lane.
  static Vec8 sample8(const float* img, const std::int32_t* index, std::int32_t sx, std::int32_t sy, const float* fx,
                      const float* fy) {
    __m256i i0;
    std::memcpy(&i0, index, sizeof i0);
    const __m256 p00 = _mm256_i32gather_ps(img, i0, 4);
    const __m256 p01 = _mm256_i32gather_ps(img, _mm256_add_epi32(i0, _mm256_set1_epi32(sx)), 4);
    const __m256 p10 = _mm256_i32gather_ps(img, _mm256_add_epi32(i0, _mm256_set1_epi32(sy)), 4);
    const __m256 p11 = _mm256_i32gather_ps(img, _mm256_add_epi32(i0, _mm256_set1_epi32(sy + sx)), 4);
    const __m256 vx = _mm256_loadu_ps(fx), vy = _mm256_loadu_ps(fy);
    const __m256 top = _mm256_fmadd_ps(vx, _mm256_sub_ps(p01, p00), p00);
    const __m256 bot = _mm256_fmadd_ps(vx, _mm256_sub_ps(p11, p10), p10);
    const __m256 out = _mm256_fmadd_ps(vy, _mm256_sub_ps(bot, top), top);
    Vec8 v;
    std::memcpy(&v, &out, sizeof v);
    return v;
  }
#endif
  // One view's warp over rows [r0, r1) of family f for C interleaved channels:
  // y[r C + c] = sum over layers, in layer order, of the bilinear sample of channel c of the view's
  // blurred layer (the operations of the C = 1 path, channel by channel).
  void warp_view_channels(size_t f, int v, const FloatImage* blurred, std::int64_t r0, std::int64_t r1, int C, float* y) const {
    const std::int64_t L = num_layers(), R = rows_per_view();
    float* yv = y + view_offset(v) * C;
    const float* img[kMaxFusedLayers];
    const std::int32_t* idx[kMaxFusedLayers];
    const float *fxs[kMaxFusedLayers], *fys[kMaxFusedLayers];
    std::int32_t sx[kMaxFusedLayers], sy[kMaxFusedLayers];
    for (std::int64_t j0 = 0; j0 < L; j0 += kMaxFusedLayers) {
      const std::int64_t nl = std::min(L - j0, kMaxFusedLayers);
      for (std::int64_t k = 0; k < nl; ++k) {
        const std::int64_t j = j0 + k;
        const std::int64_t base = (static_cast<std::int64_t>(f) * L + j) * R;
        img[k] = blurred[static_cast<size_t>(view_group_[v] * L + j)].data();
        idx[k] = tap_index_.data() + base, fxs[k] = tap_fx_.data() + base, fys[k] = tap_fy_.data() + base;
        sx[k] = layers_[static_cast<size_t>(j)].step_x * C, sy[k] = layers_[static_cast<size_t>(j)].step_y * C;
      }
#ifdef __AVX2__
      if (C == 3 && nl == 2 && j0 == 0 && L == 2) {
        // Two layers (the prototype's): the same operations as the loop below, with the taps'
        // pointers held in registers (the loop over k reloaded them from the stack for every row).
        warp_two_layers3(img[0], idx[0], fxs[0], fys[0], sx[0], sy[0], img[1], idx[1], fxs[1], fys[1], sx[1], sy[1], r0, r1, yv);
        continue;
      }
      if (C == 3) {
        std::int64_t r = r0;
        // A pixel's 3 channels in one 4-float register (the fourth lane reads the next pixel and is
        // never stored: the next row overwrites it, and the block's last row stores 3 floats). Why
        // not 8 rows at a time with gathers, channel by channel: four 4-float loads per pixel beat
        // twelve gathered floats (apply 6.4 against 8.5 ms at the realtime size, measured
        // alternately in one session; docs/PERFORMANCE.md).
        for (; r < r1; ++r) {
          __m128 acc = sample3(img[0], idx[0][r], sx[0], sy[0], fxs[0][r], fys[0][r]);
          for (std::int64_t k = 1; k < nl; ++k) acc = _mm_add_ps(acc, sample3(img[k], idx[k][r], sx[k], sy[k], fxs[k][r], fys[k][r]));
          float* out = yv + r * 3;
          if (j0 > 0) acc = _mm_add_ps(acc, _mm_setr_ps(out[0], out[1], out[2], 0.f));
          if (r + 1 < r1) {
            _mm_storeu_ps(out, acc);
          } else {
            _mm_storel_pi(reinterpret_cast<__m64*>(out), acc);
            _mm_store_ss(out + 2, _mm_movehl_ps(acc, acc));
          }
        }
        continue;
      }
#endif
      for (std::int64_t r = r0; r < r1; ++r)
        for (int c = 0; c < C; ++c) {
          float acc = j0 > 0 ? yv[r * C + c] : 0.f;
          for (std::int64_t k = 0; k < nl; ++k) {
            const float s = sample(img[k] + static_cast<std::int64_t>(idx[k][r]) * C + c, 0, sx[k], sy[k], fxs[k][r], fys[k][r]);
            acc = (k == 0 && j0 == 0) ? s : acc + s;
          }
          yv[r * C + c] = acc;
        }
    }
  }
#ifdef __AVX2__
  static void warp_two_layers3(const float* img0, const std::int32_t* idx0, const float* fx0, const float* fy0, std::int32_t sx0,
                               std::int32_t sy0, const float* img1, const std::int32_t* idx1, const float* fx1, const float* fy1,
                               std::int32_t sx1, std::int32_t sy1, std::int64_t r0, std::int64_t r1, float* yv) {
    std::int64_t r = r0;
    // Two rows at a time in the two halves of 8-float registers (the same operations lane by lane).
    const __m256i halves = _mm256_setr_epi32(0, 0, 0, 0, 1, 1, 1, 1), packed = _mm256_setr_epi32(0, 1, 2, 4, 5, 6, 7, 7);
    for (; r + 2 <= r1; r += 2) {
      const __m256 acc = _mm256_add_ps(sample3x2(img0, idx0 + r, sx0, sy0, fx0 + r, fy0 + r, halves),
                                       sample3x2(img1, idx1 + r, sx1, sy1, fx1 + r, fy1 + r, halves));
      const __m256 six = _mm256_permutevar8x32_ps(acc, packed);
      float* out = yv + r * 3;
      _mm_storeu_ps(out, _mm256_castps256_ps128(six));
      _mm_storel_pi(reinterpret_cast<__m64*>(out + 4), _mm256_extractf128_ps(six, 1));
    }
    if (r < r1) {  // an odd row count's last row: 3 floats, as the generic loop's last row
      const __m128 acc = _mm_add_ps(sample3(img0, idx0[r], sx0, sy0, fx0[r], fy0[r]), sample3(img1, idx1[r], sx1, sy1, fx1[r], fy1[r]));
      float* out = yv + r * 3;
      _mm_storel_pi(reinterpret_cast<__m64*>(out), acc);
      _mm_store_ss(out + 2, _mm_movehl_ps(acc, acc));
    }
  }
  // sample3() of rows r and r + 1 in the low and high halves.
  static __m256 sample3x2(const float* img, const std::int32_t* index, std::int32_t sx3, std::int32_t sy3, const float* fx,
                          const float* fy, __m256i halves) {
    const float* p = img + static_cast<std::int64_t>(index[0]) * 3;
    const float* q = img + static_cast<std::int64_t>(index[1]) * 3;
    const __m256 p00 = _mm256_loadu2_m128(q, p), p01 = _mm256_loadu2_m128(q + sx3, p + sx3),
                 p10 = _mm256_loadu2_m128(q + sy3, p + sy3), p11 = _mm256_loadu2_m128(q + sy3 + sx3, p + sy3 + sx3);
    // Two floats by an unaligned 64-bit load (_mm_load_sd would read a double at a float's alignment).
    const __m256 vx = _mm256_permutevar8x32_ps(_mm256_castps128_ps256(_mm_castsi128_ps(_mm_loadl_epi64(reinterpret_cast<const __m128i*>(fx)))), halves);
    const __m256 vy = _mm256_permutevar8x32_ps(_mm256_castps128_ps256(_mm_castsi128_ps(_mm_loadl_epi64(reinterpret_cast<const __m128i*>(fy)))), halves);
    const __m256 top = _mm256_fmadd_ps(vx, _mm256_sub_ps(p01, p00), p00);
    const __m256 bot = _mm256_fmadd_ps(vx, _mm256_sub_ps(p11, p10), p10);
    return _mm256_fmadd_ps(vy, _mm256_sub_ps(bot, top), top);
  }
  // sample() of the 3 channels of a pixel at once (the fourth lane: don't care).
  static __m128 sample3(const float* img, std::int32_t index, std::int32_t sx3, std::int32_t sy3, float fx, float fy) {
    const float* p = img + static_cast<std::int64_t>(index) * 3;
    const __m128 p00 = _mm_loadu_ps(p), p01 = _mm_loadu_ps(p + sx3), p10 = _mm_loadu_ps(p + sy3),
                 p11 = _mm_loadu_ps(p + sy3 + sx3);
    const __m128 vx = _mm_set1_ps(fx), vy = _mm_set1_ps(fy);
    const __m128 top = _mm_fmadd_ps(vx, _mm_sub_ps(p01, p00), p00);
    const __m128 bot = _mm_fmadd_ps(vx, _mm_sub_ps(p11, p10), p10);
    return _mm_fmadd_ps(vy, _mm_sub_ps(bot, top), top);
  }
#endif
#ifdef __AVX2__
  // The splat of 3 interleaved channels for the views of a family (one image each), rows in order
  // and the views of a row in family order, as the C = 1 path: a tap's two pixels of one layer row
  // are 6 consecutive floats, one 8-float multiply-add (the last two lanes add 0 to the next
  // pixel, which this thread owns). Needs sx == 1.
  static void splat_family3(float* const* ims, const float* const* yvs, size_t nv, const std::int32_t* idx, const float* fx,
                            const float* fy, std::int64_t R, std::int32_t sy) {
    const std::int64_t syc = static_cast<std::int64_t>(sy) * 3;
    // The weights and values are built with broadcasts and one permute rather than element by element
    // (those inserts all queue on one shuffle port: the splat ran 10 % slower). The same products:
    // lanes 0-2 of fma(tx, -1, 1) are 1 - tx, lanes 3-5 are tx, lanes 6-7 are 0.
    const __m256 one_minus = _mm256_setr_ps(1, 1, 1, 0, 0, 0, 0, 0), sign = _mm256_setr_ps(-1, -1, -1, 1, 1, 1, 0, 0);
    const __m256 ones = _mm256_set1_ps(1.f);
    const __m256i pick = _mm256_setr_epi32(0, 1, 2, 0, 1, 2, 0, 0);
    const __m256 first_six = _mm256_castsi256_ps(_mm256_setr_epi32(-1, -1, -1, -1, -1, -1, 0, 0));
    for (std::int64_t r = 0; r < R; ++r) {
      const __m256 x_weights = _mm256_fmadd_ps(_mm256_broadcast_ss(fx + r), sign, one_minus);
      const __m256 ty = _mm256_broadcast_ss(fy + r);
      const __m256 top = _mm256_mul_ps(x_weights, _mm256_sub_ps(ones, ty));
      const __m256 bot = _mm256_mul_ps(x_weights, ty);
      const std::int64_t at = static_cast<std::int64_t>(idx[r]) * 3;
      const bool last = r + 1 == R;  // its fourth float may lie past y
      for (size_t k = 0; k < nv; ++k) {
        const float* v = yvs[k] + r * 3;
        _mm_prefetch(reinterpret_cast<const char*>(v + 3 * 96), _MM_HINT_T0);
        const __m256 val = last ? _mm256_setr_ps(v[0], v[1], v[2], v[0], v[1], v[2], 0.f, 0.f)
                                : _mm256_and_ps(_mm256_permutevar8x32_ps(_mm256_castps128_ps256(_mm_loadu_ps(v)), pick), first_six);
        float* p = ims[k] + at;
        _mm256_storeu_ps(p, _mm256_fmadd_ps(top, val, _mm256_loadu_ps(p)));
        _mm256_storeu_ps(p + syc, _mm256_fmadd_ps(bot, val, _mm256_loadu_ps(p + syc)));
      }
    }
  }
#endif
  // One view's splat of kC interleaved channels into a (group, layer) image, rows in order: the
  // weights of a tap are computed once for its kC values.
  template <int kC>
  static void splat_view_channels(float* img, const std::int32_t* idx, const float* fx, const float* fy, std::int64_t R,
                                  std::int32_t sx, std::int32_t sy, const float* yv) {
    const std::int64_t sxc = static_cast<std::int64_t>(sx) * kC, syc = static_cast<std::int64_t>(sy) * kC;
    for (std::int64_t r = 0; r < R; ++r) {
      const float tx = fx[r], ty = fy[r];
      const auto [w00, w01, w10, w11] = bilinear_weights(tx, ty);
      float* p = img + static_cast<std::int64_t>(idx[r]) * kC;
      const float* value = yv + r * kC;
      for (int c = 0; c < kC; ++c) splat_weighted(p + c, sxc, syc, w00, w01, w10, w11, value[c]);
    }
  }
  // A tap's four weights (its pixel, the right, the lower and the lower right neighbour): one
  // expression for every splat, whose paths' equal bits lean on their being the same.
  static std::array<float, 4> bilinear_weights(float tx, float ty) {
    return {(1 - tx) * (1 - ty), tx * (1 - ty), (1 - tx) * ty, tx * ty};
  }
  // One value into a tap's four pixels with its weights (neighbours sx and sy floats away), fused as
  // the vector splats are (see sample()): the one-channel and interleaved scalar splats all take it.
  static void splat_weighted(float* p, std::int64_t sx, std::int64_t sy, float w00, float w01, float w10, float w11, float value) {
    p[0] = std::fma(w00, value, p[0]);
    p[sx] = std::fma(w01, value, p[sx]);
    p[sy] = std::fma(w10, value, p[sy]);
    p[sy + sx] = std::fma(w11, value, p[sy + sx]);
  }
  static void splat(float* img, std::int32_t index, std::int32_t sx, std::int32_t sy, float fx, float fy, float value) {
    const auto [w00, w01, w10, w11] = bilinear_weights(fx, fy);
    splat_weighted(img + index, sx, sy, w00, w01, w10, w11, value);
  }

  // One row of a correlation over one column span: out(c) (=, or += when `accumulate`)
  // sum_k w_k src(row + dr_k, c + dc_k) for c in the span, src zero beyond the layer's border. Each
  // output pixel sums the taps in list order, whichever branch computes it (so the bits do not
  // depend on where a span starts); the interior takes 32 columns at a time in registers.
  //
  // With C interleaved channels a row is W * C floats and a tap's column offset dc is dc * C floats:
  // the same loops over elements instead of pixels (the span becomes [lo C, hi C + C - 1]), and
  // each element still sums the taps in list order, so channel c gets the bits of a C = 1 call.
  static void correlate_span(const float* src, const LayerGeometry& lg, const std::vector<KernelTap>& taps, int row,
                             RowSpan pixel_span, float* out, bool accumulate, int C) {
    const int W = lg.width * C;
    const RowSpan span{pixel_span.lo * C, pixel_span.hi * C + C - 1};
    // The taps whose source row exists, with that row; and how far they reach sideways.
    const float* ptr[detail::kFastModelMaxDirectTaps];
    float wt[detail::kFastModelMaxDirectTaps];
    int dcs[detail::kFastModelMaxDirectTaps];
    int n = 0, reach_left = 0, reach_right = 0;
    for (const KernelTap& kt : taps) {
      const int sr = row + kt.dr;
      if (sr < 0 || sr >= lg.height) continue;
      ptr[n] = src + static_cast<std::int64_t>(sr) * W;
      wt[n] = kt.w;
      dcs[n] = kt.dc * C;
      reach_left = std::max(reach_left, -dcs[n]), reach_right = std::max(reach_right, dcs[n]);
      ++n;
    }
    auto store = [&](int c, float v) { out[c] = accumulate ? out[c] + v : v; };
    // Columns near the border: tap by tap, skipping those that read beyond it.
    auto edge_column = [&](int c) {
      float acc = 0.f;
      for (int k = 0; k < n; ++k)
        if (c + dcs[k] >= 0 && c + dcs[k] < W) acc += wt[k] * ptr[k][c + dcs[k]];
      store(c, acc);
    };
    const int inner_lo = std::max(span.lo, reach_left), inner_hi = std::min(span.hi, W - 1 - reach_right);
    int c = span.lo;
    for (; c <= span.hi && c < inner_lo; ++c) edge_column(c);
#ifdef __AVX__
    // 64 columns at a time: eight independent sums hide the multiply-add's latency (four left
    // the correlation waiting on it), each column still summing the taps in list order.
    for (; c + 64 <= inner_hi + 1; c += 64) {
      Vec8 a0{}, a1{}, a2{}, a3{}, a4{}, a5{}, a6{}, a7{};
      for (int k = 0; k < n; ++k) {
        const Vec8 w = broadcast8(wt[k]);
        const float* p = ptr[k] + c + dcs[k];
        a0 += w * load8(p), a1 += w * load8(p + 8), a2 += w * load8(p + 16), a3 += w * load8(p + 24);
        a4 += w * load8(p + 32), a5 += w * load8(p + 40), a6 += w * load8(p + 48), a7 += w * load8(p + 56);
      }
      if (accumulate) {
        a0 += load8(out + c), a1 += load8(out + c + 8), a2 += load8(out + c + 16), a3 += load8(out + c + 24);
        a4 += load8(out + c + 32), a5 += load8(out + c + 40), a6 += load8(out + c + 48), a7 += load8(out + c + 56);
      }
      store8(out + c, a0), store8(out + c + 8, a1), store8(out + c + 16, a2), store8(out + c + 24, a3);
      store8(out + c + 32, a4), store8(out + c + 40, a5), store8(out + c + 48, a6), store8(out + c + 56, a7);
    }
    for (; c + 32 <= inner_hi + 1; c += 32) {
      Vec8 a0{}, a1{}, a2{}, a3{};
      for (int k = 0; k < n; ++k) {
        const Vec8 w = broadcast8(wt[k]);
        const float* p = ptr[k] + c + dcs[k];
        a0 += w * load8(p), a1 += w * load8(p + 8), a2 += w * load8(p + 16), a3 += w * load8(p + 24);
      }
      if (accumulate) a0 += load8(out + c), a1 += load8(out + c + 8), a2 += load8(out + c + 16), a3 += load8(out + c + 24);
      store8(out + c, a0), store8(out + c + 8, a1), store8(out + c + 16, a2), store8(out + c + 24, a3);
    }
    for (; c + 8 <= inner_hi + 1; c += 8) {
      Vec8 a{};
      for (int k = 0; k < n; ++k) a += broadcast8(wt[k]) * load8(ptr[k] + c + dcs[k]);
      if (accumulate) a += load8(out + c);
      store8(out + c, a);
    }
#endif
    for (; c <= inner_hi; ++c) {
      float acc = 0.f;
      for (int k = 0; k < n; ++k) acc += wt[k] * ptr[k][c + dcs[k]];
      store(c, acc);
    }
    for (; c <= span.hi; ++c) edge_column(c);
  }

  // The whole layer through cv::filter2D (large kernels: OpenCV takes a DFT), zero borders.
  // C interleaved channels: a C-channel image, which filter2D blurs channel by channel.
  static void blur_whole(const float* src, float* out, const LayerGeometry& lg, const FastKernel& k, bool adjoint, int C) {
    const cv::Mat s(lg.height, lg.width, CV_32FC(C), const_cast<float*>(src));
    cv::Mat o(lg.height, lg.width, CV_32FC(C), out);
    cv::Mat kernel = k.dense;
    if (adjoint) cv::flip(k.dense, kernel, -1);
    cv::filter2D(s, o, CV_32F, kernel, cv::Point(-1, -1), 0, cv::BORDER_CONSTANT);
  }

  std::vector<int> view_group_;       // focus group of each view
  std::vector<int> group_views_;      // a representative view of each group
  std::vector<LayerGeometry> layers_;
  std::vector<FastKernel> kernels_;   // [group * L + layer]
  std::vector<std::vector<int>> families_;  // views sharing their chief-ray taps (one gaze, any focus)
  // Warp taps, [(family * L + layer) * rows_per_view + row]: top-left pixel (or the layer's zero
  // pixel), and the weights of the right and lower neighbours.
  std::vector<std::int32_t> tap_index_;
  std::vector<float> tap_fx_, tap_fy_;
  std::vector<std::vector<RowSpan>> touched_;      // [group * L + layer][layer row]: pixels the warps read
  std::vector<std::vector<RowSpan>> adjoint_out_;  // [group * L + layer][layer row]: where P^T can be non-zero
  std::vector<WorkItem> apply_items_, adjoint_items_;
  std::vector<WarpItem> warp_items_;  // the full apply's: every family, in blocks of kWarpBlock rows
  ProductPlan product_plan_;  // the full products' (make_product_plan)
  bool all_direct_ = true;   // every kernel is summed directly (none goes through filter2D)
  mutable std::mutex pool_mutex_;
  mutable std::vector<std::unique_ptr<Scratch>> pool_;
};

}  // namespace

std::uint64_t estimate_model_bytes(ModelKind kind, const ModelSetup& setup) {
  const double rows = static_cast<double>(setup.kept_rows.empty() ? setup.retina.pixel_count() : setup.kept_rows.size()) *
                      static_cast<double>(setup.views.size());
  const double L = static_cast<double>(setup.stack.layers.size());
  double cols = 0;
  for (const auto& l : setup.stack.layers) cols += static_cast<double>(l.sampling.pixel_count());
  // Fast: 12 bytes per tap (index, fx, fy), an upper bound: views of one gaze share their taps.
  if (kind == ModelKind::kFast) return static_cast<std::uint64_t>(rows * L * 12 + cols * 4 * 2 * 16);
  // Exact, matrix-free: the plane maps only (rows are traced on the fly); the precomputed rows are
  // added by the model itself only when they fit its budget.
  double maps = 0;
  for (const auto& v : setup.views)
    for (size_t j = 0; j < setup.stack.layers.size(); ++j)
      maps += static_cast<double>(v.samples_of_layer(j).size()) * sizeof(PlaneMap);
  return static_cast<std::uint64_t>(maps + cols * 4 * 16);
}

Result<std::unique_ptr<ForwardModel>> make_forward_model(ModelKind kind, ModelSetup setup) {
  FRO_RETURN_IF_ERROR(validate(setup));
  std::int64_t cols = 0;
  for (const auto& l : setup.stack.layers) cols += l.sampling.pixel_count();
  const double rows = static_cast<double>(setup.kept_rows.empty() ? setup.retina.pixel_count() : setup.kept_rows.size()) *
                      static_cast<double>(setup.views.size());
  if (cols >= (std::int64_t{1} << 31)) return ResourceExhausted("model: layer pixels exceed 32-bit indices");
  if (rows >= 9e18) return ResourceExhausted("model: too many rows");
  if (kind == ModelKind::kExact) return std::unique_ptr<ForwardModel>(new ExactModel(std::move(setup)));
  return std::unique_ptr<ForwardModel>(new FastModel(std::move(setup)));
}

}  // namespace fro::solver
