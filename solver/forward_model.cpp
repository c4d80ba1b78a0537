#include "solver/forward_model.h"

#include <omp.h>

#include <algorithm>
#include <chrono>
#include <cmath>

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

// The per-sample, per-layer plane maps of every view: maps[(s * L) + j].
struct ViewMaps {
  std::vector<PlaneMap> maps;
  int samples = 0;
  float sample_weight = 1.f;
};

std::vector<ViewMaps> build_view_maps(const ModelSetup& s) {
  std::vector<ViewMaps> out;
  const size_t L = s.stack.layers.size();
  for (const View& v : s.views) {
    ViewMaps vm;
    vm.samples = static_cast<int>(v.samples.size());
    vm.sample_weight = 1.f / vm.samples;
    for (const auto& smp : v.samples)
      for (size_t j = 0; j < L; ++j)
        vm.maps.push_back(detail::make_plane_map(v, smp, s.retina, s.stack.layers[j].depth_d, s.stack.layers[j].sampling));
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

// A run of consecutive layer pixels in one row of the matrix: columns col .. col + len - 1, whose
// values lie consecutively in the block's value array. Footprints are small 2D patches, so a row is a
// few short runs: one index per run instead of one per value, and contiguous loads.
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
    for (int s = 0; s < vm.samples; ++s) {
      double c, r;
      if (!vm.maps[s * L + j].map(cr, rr, &c, &r)) continue;
      BilinearTap t = detail::bilinear_tap(c, r, ls.width, ls.height);
      if (t.index < 0) continue;
      sc.taps.push_back(t);
      const int tc = t.index % ls.width, trow = t.index / ls.width;
      cmin = std::min(cmin, tc), cmax = std::max(cmax, tc + (t.step_x ? 1 : 0));
      rmin = std::min(rmin, trow), rmax = std::max(rmax, trow + (t.step_y ? 1 : 0));
    }
    if (sc.taps.empty()) continue;
    const int pw = cmax - cmin + 1, ph = rmax - rmin + 1;
    const float w = vm.sample_weight;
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

// Bytes per merged row, measured on a sample of rows of every view.
double mean_row_bytes(const ModelSetup& setup, const std::vector<ViewMaps>& maps, const std::vector<std::int32_t>& kept) {
  std::vector<std::int64_t> offsets{0};
  for (const auto& l : setup.stack.layers) offsets.push_back(offsets.back() + l.sampling.pixel_count());
  RowScratch sc;
  std::vector<Run> runs;
  std::vector<float> vals;
  std::int64_t rows = 0;
  const size_t probes = std::min<size_t>(kept.size(), 24);
  for (size_t v = 0; v < maps.size(); v += std::max<size_t>(1, maps.size() / 12)) {
    for (size_t i = 0; i < probes; ++i) {
      merged_row(setup, offsets, maps[v], kept[(i * 7919 + kept.size() / 2) % kept.size()], sc, runs, vals);
      ++rows;
    }
  }
  // Bytes per row: values, runs, and the two row pointers.
  return rows ? (4.0 * vals.size() + 8.0 * runs.size()) / rows + 16.0 : 0.0;
}

constexpr std::int64_t kBlockRows = 2048;

class ExactModel final : public ForwardModel {
 public:
  explicit ExactModel(ModelSetup setup) : ForwardModel(std::move(setup)) {
    const double t0 = now_s();
    maps_ = build_view_maps(setup_);
    const double bytes = mean_row_bytes(setup_, maps_, kept_rows_) * static_cast<double>(rows()) * 1.1;
    if (setup_.precompute_budget_bytes > 0 && bytes <= static_cast<double>(setup_.precompute_budget_bytes)) precompute();
    setup_seconds_ = now_s() - t0;
  }
  std::string name() const override { return precomputed_ ? "exact (merged sparse rows, runs)" : "exact (matrix-free)"; }

  std::uint64_t memory_bytes() const override {
    std::uint64_t b = 0;
    for (const auto& blk : blocks_)
      b += (blk.run_ptr.capacity() + blk.val_ptr.capacity()) * 8 + blk.runs.capacity() * sizeof(Run) + blk.val.capacity() * 4;
    for (const auto& m : maps_) b += m.maps.capacity() * sizeof(PlaneMap);
    return b;
  }

  void apply(const float* x, float* y) const override {
    const std::int64_t nb = num_blocks();
#pragma omp parallel for schedule(dynamic) if (nb > 16)
    for (std::int64_t b = 0; b < nb; ++b) {
      const std::int64_t r0 = b * kBlockRows, r1 = std::min(rows(), r0 + kBlockRows);
      if (precomputed_) {
        const Block& blk = blocks_[b];
        for (std::int64_t r = r0; r < r1; ++r) {
          float acc = 0;
          const float* v = blk.val.data() + blk.val_ptr[r - r0];
          for (std::int64_t k = blk.run_ptr[r - r0]; k < blk.run_ptr[r - r0 + 1]; ++k) {
            const float* xs = x + blk.runs[k].col;
            const int n = blk.runs[k].len;
#pragma omp simd reduction(+ : acc)
            for (int i = 0; i < n; ++i) acc += v[i] * xs[i];
            v += n;
          }
          y[r] = acc;
        }
      } else {
        for (std::int64_t r = r0; r < r1; ++r) y[r] = free_row_apply(r, x);
      }
    }
  }

  void adjoint(const float* y, float* x) const override {
    const std::int64_t n = cols(), nb = num_blocks();
    // Each thread scatters a fixed range of blocks (static schedule) into its own copy, and the copies
    // are added in thread order afterwards: float addition is not associative, so this is what makes
    // the result identical run to run for a fixed thread count (a dynamic schedule or a critical
    // section adds in whatever order the threads finish).
    const int team = nb > 16 ? omp_get_max_threads() : 1;
    std::vector<std::vector<float>> partial(static_cast<size_t>(team));
#pragma omp parallel num_threads(team) if (team > 1)
    {
      std::vector<float>& local = partial[static_cast<size_t>(omp_get_thread_num())];
      local.assign(static_cast<size_t>(n), 0.f);
#pragma omp for schedule(static)
      for (std::int64_t b = 0; b < nb; ++b) {
        const std::int64_t r0 = b * kBlockRows, r1 = std::min(rows(), r0 + kBlockRows);
        if (precomputed_) {
          const Block& blk = blocks_[b];
          for (std::int64_t r = r0; r < r1; ++r) {
            const float yr = y[r];
            if (yr == 0.f) continue;
            const float* v = blk.val.data() + blk.val_ptr[r - r0];
            for (std::int64_t k = blk.run_ptr[r - r0]; k < blk.run_ptr[r - r0 + 1]; ++k) {
              float* xs = local.data() + blk.runs[k].col;
              const int len = blk.runs[k].len;
#pragma omp simd
              for (int i = 0; i < len; ++i) xs[i] += v[i] * yr;
              v += len;
            }
          }
        } else {
          for (std::int64_t r = r0; r < r1; ++r)
            if (y[r] != 0.f) free_row_adjoint(r, y[r], local.data());
        }
      }
    }
#pragma omp parallel for schedule(static) if (n > 32768 && team > 1)
    for (std::int64_t i = 0; i < n; ++i) {
      float sum = 0.f;
      for (const std::vector<float>& p : partial)
        if (!p.empty()) sum += p[static_cast<size_t>(i)];
      x[i] = sum;
    }
  }

 private:
  struct Block {
    std::vector<std::int64_t> run_ptr;  // per row, into runs
    std::vector<std::int64_t> val_ptr;  // per row, into val
    std::vector<Run> runs;
    std::vector<float> val;
  };

  std::int64_t num_blocks() const { return (rows() + kBlockRows - 1) / kBlockRows; }

  void precompute() {
    const std::int64_t nb = num_blocks();
    blocks_.resize(static_cast<size_t>(nb));
#pragma omp parallel if (nb > 16)
    {
      RowScratch sc;
#pragma omp for schedule(dynamic)
      for (std::int64_t b = 0; b < nb; ++b) {
        Block& blk = blocks_[b];
        const std::int64_t r0 = b * kBlockRows, r1 = std::min(rows(), r0 + kBlockRows);
        blk.run_ptr.reserve(static_cast<size_t>(r1 - r0 + 1));
        blk.val_ptr.reserve(static_cast<size_t>(r1 - r0 + 1));
        blk.run_ptr.push_back(0);
        blk.val_ptr.push_back(0);
        for (std::int64_t r = r0; r < r1; ++r) {
          const int view = static_cast<int>(r / rows_per_view());
          merged_row(setup_, layer_offsets_, maps_[view], kept_rows_[r % rows_per_view()], sc, blk.runs, blk.val);
          blk.run_ptr.push_back(static_cast<std::int64_t>(blk.runs.size()));
          blk.val_ptr.push_back(static_cast<std::int64_t>(blk.val.size()));
        }
        blk.runs.shrink_to_fit();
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
    for (int s = 0; s < vm.samples; ++s)
      for (size_t j = 0; j < L; ++j) {
        const auto& ls = setup_.stack.layers[j].sampling;
        double c, rw;
        if (!vm.maps[s * L + j].map(cr, rr, &c, &rw)) continue;
        const BilinearTap t = detail::bilinear_tap(c, rw, ls.width, ls.height);
        if (t.index >= 0) fn(layer_offsets_[j], t, vm.sample_weight);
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

// The fast model: B_{j,g} = K_{j,g} * x_j (a disk blur, the pupil samples' footprint at gaze 0,
// per layer and focus group), then per view and layer a bilinear warp of B along the chief ray
// (pupil centre sample; exact for that ray). Adjoint: splat, then correlate with the flipped kernel.
class FastModel final : public ForwardModel {
 public:
  explicit FastModel(ModelSetup setup) : ForwardModel(std::move(setup)) {
    const double t0 = now_s();
    const size_t L = setup_.stack.layers.size();
    // Focus groups: views sharing focus and pupil samples share the blur kernels.
    for (const View& v : setup_.views) {
      int g = -1;
      for (size_t k = 0; k < group_views_.size(); ++k) {
        const View& o = setup_.views[group_views_[k]];
        if (o.focus_d == v.focus_d && o.samples.size() == v.samples.size() &&
            std::equal(o.samples.begin(), o.samples.end(), v.samples.begin(),
                       [](auto& a, auto& b) { return a.sx == b.sx && a.sy == b.sy; })) {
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
    for (int rep : group_views_) {
      const View& v = setup_.views[rep];
      for (size_t j = 0; j < L; ++j) kernels_.push_back(make_kernel(v, setup_.stack.layers[j]));
    }
    // Warp taps: the chief ray of each view onto each layer, for every kept row.
    const std::int64_t R = rows_per_view();
    warp_.resize(static_cast<size_t>(R * num_views() * L));
    for (int v = 0; v < num_views(); ++v) {
      View chief = setup_.views[v];
      for (size_t j = 0; j < L; ++j) {
        const auto& ls = setup_.stack.layers[j].sampling;
        const PlaneMap pm = detail::make_plane_map(chief, {0, 0}, setup_.retina, setup_.stack.layers[j].depth_d, ls);
        BilinearTap* out = warp_.data() + (static_cast<std::int64_t>(v) * L + j) * R;
#pragma omp parallel for if (R > 32768)
        for (std::int64_t r = 0; r < R; ++r) {
          const std::int32_t p = kept_rows_[r];
          double c, rw;
          out[r] = pm.map(p % setup_.retina.width, p / setup_.retina.width, &c, &rw)
                       ? detail::bilinear_tap(c, rw, ls.width, ls.height)
                       : BilinearTap{};
        }
      }
    }
    setup_seconds_ = now_s() - t0;
  }

  std::string name() const override { return "fast (disk blur + chief-ray homography)"; }

  std::uint64_t memory_bytes() const override {
    std::uint64_t b = warp_.capacity() * sizeof(BilinearTap);
    for (const auto& k : kernels_) b += k.total() * 4;
    return b + static_cast<std::uint64_t>(group_views_.size()) * cols() * 4 * 2;
  }

  void apply(const float* x, float* y) const override {
    const size_t L = setup_.stack.layers.size();
    const size_t G = group_views_.size();
    std::vector<cv::Mat> blurred(G * L);
    for (size_t g = 0; g < G; ++g)
      for (size_t j = 0; j < L; ++j) blurred[g * L + j] = blur(layer_mat(x, j), kernels_[g * L + j], false);
    const std::int64_t R = rows_per_view();
#pragma omp parallel for schedule(static) if (rows() > 32768)
    for (int v = 0; v < num_views(); ++v) {
      float* yv = y + view_offset(v);
      std::fill(yv, yv + R, 0.f);
      for (size_t j = 0; j < L; ++j) {
        const float* img = blurred[view_group_[v] * L + j].ptr<float>();
        const BilinearTap* taps = warp_.data() + (static_cast<std::int64_t>(v) * L + j) * R;
        for (std::int64_t r = 0; r < R; ++r) yv[r] += detail::sample_bilinear(img, taps[r]);
      }
    }
  }

  void adjoint(const float* y, float* x) const override {
    const size_t L = setup_.stack.layers.size();
    const size_t G = group_views_.size();
    const std::int64_t R = rows_per_view();
    std::vector<cv::Mat> acc(G * L);
    for (size_t g = 0; g < G; ++g)
      for (size_t j = 0; j < L; ++j) {
        const auto& ls = setup_.stack.layers[j].sampling;
        acc[g * L + j] = cv::Mat::zeros(ls.height, ls.width, CV_32FC1);
      }
    // Views of one group splat into the same image: parallel over (group, layer) targets, each
    // thread walking that target's views, so no two threads write one image.
#pragma omp parallel for schedule(dynamic) if (rows() > 32768)
    for (std::int64_t t = 0; t < static_cast<std::int64_t>(G * L); ++t) {
      const size_t g = static_cast<size_t>(t) / L, j = static_cast<size_t>(t) % L;
      float* img = acc[t].ptr<float>();
      for (int v = 0; v < num_views(); ++v) {
        if (view_group_[v] != static_cast<int>(g)) continue;
        const float* yv = y + view_offset(v);
        const BilinearTap* taps = warp_.data() + (static_cast<std::int64_t>(v) * L + j) * R;
        for (std::int64_t r = 0; r < R; ++r) detail::splat_bilinear(img, taps[r], yv[r]);
      }
    }
    std::fill(x, x + cols(), 0.f);
    for (size_t j = 0; j < L; ++j) {
      cv::Mat xj = layer_mat(x, j);
      for (size_t g = 0; g < G; ++g) xj += blur(acc[g * L + j], kernels_[g * L + j], true);
    }
  }

 private:
  cv::Mat layer_mat(const float* x, size_t j) const {
    const auto& ls = setup_.stack.layers[j].sampling;
    return cv::Mat(ls.height, ls.width, CV_32FC1, const_cast<float*>(x + layer_offset(static_cast<int>(j))));
  }

  // The footprint of the pupil samples on layer j for a viewer focused at f, at gaze 0: sample s
  // lands at tangent offset s (d_j - f), splatted bilinearly into a kernel of layer pixels.
  cv::Mat make_kernel(const View& v, const optics::Layer& layer) const {
    const double cu = layer.sampling.width / layer.sampling.tangent_span_x();
    const double rv = layer.sampling.height / layer.sampling.tangent_span_y();
    const double dd = layer.depth_d - v.focus_d;
    double reach = 0;
    for (const auto& s : v.samples) reach = std::max({reach, std::abs(s.sx * dd * cu), std::abs(s.sy * dd * rv)});
    const int half = static_cast<int>(std::ceil(reach)) + 1;
    cv::Mat k = cv::Mat::zeros(2 * half + 1, 2 * half + 1, CV_32FC1);
    const float w = 1.f / static_cast<float>(v.samples.size());
    for (const auto& s : v.samples) {
      const double c = half + s.sx * dd * cu, r = half - s.sy * dd * rv;
      const int c0 = static_cast<int>(std::floor(c)), r0 = static_cast<int>(std::floor(r));
      const float fx = static_cast<float>(c - c0), fy = static_cast<float>(r - r0);
      k.at<float>(r0, c0) += w * (1 - fx) * (1 - fy);
      k.at<float>(r0, c0 + 1) += w * fx * (1 - fy);
      k.at<float>(r0 + 1, c0) += w * (1 - fx) * fy;
      k.at<float>(r0 + 1, c0 + 1) += w * fx * fy;
    }
    // Trim empty borders (a pinhole gives a 1x1 kernel).
    while (k.rows > 1 && cv::countNonZero(k.row(0)) == 0 && cv::countNonZero(k.row(k.rows - 1)) == 0 &&
           cv::countNonZero(k.col(0)) == 0 && cv::countNonZero(k.col(k.cols - 1)) == 0)
      k = k(cv::Rect(1, 1, k.cols - 2, k.rows - 2)).clone();
    return k;
  }

  // Correlation with zero borders; `adjoint` correlates with the point-reflected kernel.
  static cv::Mat blur(const cv::Mat& src, const cv::Mat& kernel, bool adjoint) {
    if (kernel.rows == 1 && kernel.cols == 1) return src * kernel.at<float>(0, 0);
    cv::Mat k = kernel, out;
    if (adjoint) cv::flip(kernel, k, -1);
    cv::filter2D(src, out, CV_32F, k, cv::Point(-1, -1), 0, cv::BORDER_CONSTANT);
    return out;
  }

  std::vector<int> view_group_;   // focus group of each view
  std::vector<int> group_views_;  // a representative view of each group
  std::vector<cv::Mat> kernels_;  // [group * L + layer]
  std::vector<BilinearTap> warp_; // [(view * L + layer) * rows_per_view + row]
};

}  // namespace

std::uint64_t estimate_model_bytes(ModelKind kind, const ModelSetup& setup) {
  const double rows = static_cast<double>(setup.kept_rows.empty() ? setup.retina.pixel_count() : setup.kept_rows.size()) *
                      static_cast<double>(setup.views.size());
  const double L = static_cast<double>(setup.stack.layers.size());
  double cols = 0;
  for (const auto& l : setup.stack.layers) cols += static_cast<double>(l.sampling.pixel_count());
  if (kind == ModelKind::kFast) return static_cast<std::uint64_t>(rows * L * sizeof(BilinearTap) + cols * 4 * 2 * 16);
  // Exact, matrix-free: the plane maps only (rows are traced on the fly); the precomputed rows are
  // added by the model itself only when they fit its budget.
  double maps = 0;
  for (const auto& v : setup.views) maps += static_cast<double>(v.samples.size()) * L * sizeof(PlaneMap);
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
