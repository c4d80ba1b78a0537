#include "solver/fast_target_renderer.h"

#include <algorithm>
#include <bit>
#include <chrono>
#include <cmath>
#ifdef __AVX2__
#include <immintrin.h>
#endif
#include <cstring>
#include <numeric>

#include <omp.h>
#include <opencv2/imgproc.hpp>

#include "solver/ray_geometry.h"

namespace fro::solver::detail {
namespace {

double now_s() { return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count(); }

bool same_chief_ray(const View& a, const View& b) { return a.pupil == b.pupil && a.rotation == b.rotation; }

// images[1 + c] = the plane's channel c as the targets take it, times alpha (images[0]; the image
// sizes and types as given): the mean for one channel of a colour plane, the grey channel repeated
// for three channels of a grey plane. One pass over the rows, in parallel; only the rows flagged in
// `rows` when it is given. Why: split, mean and a mul per channel were five passes and four new
// images per changed plane and frame, 1.2 ms of a realtime frame's 6.7 ms of targets
// (docs/PERFORMANCE.md, session 10).
void premultiplied_channels(const cv::Mat& color, int channels, std::vector<cv::Mat>& images, const std::vector<char>* rows) {
  const int in = color.channels();
#pragma omp parallel for schedule(static) if (color.total() > 65536)
  for (int r = 0; r < color.rows; ++r) {
    if (rows && !(*rows)[static_cast<size_t>(r)]) continue;
    const float* a = images[0].ptr<float>(r);
    const float* px = color.ptr<float>(r);
    float* out[3] = {images[1].ptr<float>(r), channels > 1 ? images[2].ptr<float>(r) : nullptr, channels > 2 ? images[3].ptr<float>(r) : nullptr};
    for (int x = 0; x < color.cols; ++x) {
      const float* v = px + static_cast<std::ptrdiff_t>(x) * in;
      if (channels == 1) out[0][x] = (in == 3 ? (v[0] + v[1] + v[2]) / 3.f : v[0]) * a[x];
      else
        for (int c = 0; c < 3; ++c) out[c][x] = v[in == 3 ? c : 0] * a[x];
    }
  }
}

bool all_transparent(const ScenePlane& p) { return !p.alpha.empty() && cv::countNonZero(p.alpha > 0) == 0; }

// Sets mask(r, c) to 1 where `now` differs from `before` in any channel (mask: CV_8UC1, the
// image's size, or'ed into), counting the pixels it newly set; sets row_changed[r] (or'ed into) where
// the row's bytes differ at all; and says whether any value of `now` is positive (`any_positive`,
// optional). Returns false when a value of `now` lies outside [0, 1] or is not finite (what an
// incremental frame needs of validate(): its structure was validated before). In blocks of rows on
// the threads: the range's min and max and the integer count do not depend on the split.
bool mark_changes(const cv::Mat& now, const cv::Mat& before, cv::Mat& mask, std::vector<char>& row_changed, std::int64_t* count,
                  bool* any_positive) {
  const int ch = now.channels(), n = now.cols * ch;
  constexpr int kBlockRows = 16;
  const int blocks = (now.rows + kBlockRows - 1) / kBlockRows;
  std::vector<ValueRange> ranges(static_cast<size_t>(blocks));
  std::int64_t newly_set = 0;
#pragma omp parallel for schedule(static) reduction(+ : newly_set) if (now.total() > 65536)
  for (int b = 0; b < blocks; ++b) {
    const int r0 = b * kBlockRows, r1 = std::min(now.rows, r0 + kBlockRows);
    ranges[static_cast<size_t>(b)] = value_range(now.rowRange(r0, r1));
    for (int r = r0; r < r1; ++r) {
      const float* a = now.ptr<float>(r);
      const float* p = before.ptr<float>(r);
      if (std::memcmp(a, p, static_cast<size_t>(n) * sizeof(float)) == 0) continue;  // a row without changes
      row_changed[static_cast<size_t>(r)] = 1;
      std::uint8_t* m = mask.ptr<std::uint8_t>(r);
      for (int c = 0; c < now.cols; ++c) {
        bool d = false;
        for (int k = 0; k < ch; ++k) d |= a[c * ch + k] != p[c * ch + k];
        if (d && !m[c]) m[c] = 1, ++newly_set;
      }
    }
  }
  *count += newly_set;
  bool finite = true;
  float lo = 0.f, hi = 0.f;
  for (size_t b = 0; b < ranges.size(); ++b) {
    finite = finite && ranges[b].finite;
    lo = b == 0 ? ranges[b].lo : std::min(lo, ranges[b].lo);
    hi = b == 0 ? ranges[b].hi : std::max(hi, ranges[b].hi);
  }
  if (any_positive) *any_positive = hi > 0.f;
  return finite && lo >= 0.f && hi <= 1.f;
}

// Front-to-back compositing, one step: a plane adds its premultiplied colour times what the planes
// before it let through, and lets through what its (blurred) alpha leaves. Both render paths call
// these, so that their rows agree bit for bit.
// add_behind is one fused multiply-add, written out: the vector compositing takes the same.
inline float add_behind(float acc, float transmit, float seen) { return std::fma(transmit, seen, acc); }
inline float let_through(float transmit, float alpha_seen) { return transmit * (1.f - std::clamp(alpha_seen, 0.f, 1.f)); }
#ifdef __AVX2__
// std::clamp(v, 0, 1) lane by lane, NaN kept as std::clamp keeps it.
inline __m256 clamp01(__m256 v) {
  v = _mm256_blendv_ps(v, _mm256_setzero_ps(), _mm256_cmp_ps(v, _mm256_setzero_ps(), _CMP_LT_OQ));
  return _mm256_blendv_ps(v, _mm256_set1_ps(1.f), _mm256_cmp_ps(_mm256_set1_ps(1.f), v, _CMP_LT_OQ));
}
#endif

}  // namespace

nlohmann::json FastTargetReport::to_json() const {
  return {{"full", full},
          {"full_reason", full_reason},
          {"tiles_total", tiles_total},
          {"tiles_rendered", tiles_rendered},
          {"tile_fraction", tile_fraction()},
          {"rows_total", rows_total},
          {"rows_rendered", rows_rendered},
          {"planes", planes},
          {"planes_changed", planes_changed},
          {"seconds", seconds}};
}

Status validate(const FastTargetGeometry& g) {
  if (g.views.empty()) return InvalidArgument("fast targets: views is empty");
  for (size_t v = 0; v < g.views.size(); ++v)
    if (g.views[v].samples.empty()) return InvalidArgument("fast targets: views[" + std::to_string(v) + "] has no pupil samples");
  FRO_RETURN_IF_ERROR(optics::validate(g.retina, "fast targets: retina"));
  if (g.retina.pixel_count() > (std::int64_t{1} << 28)) return ResourceExhausted("fast targets: retina over 2^28 pixels");
  const auto& fov = g.default_fov_deg;
  if (!(fov.first > 0 && fov.first < 180 && fov.second > 0 && fov.second < 180))
    return InvalidArgument("fast targets: default_fov_deg must lie in (0, 180), got " + std::to_string(fov.first) + " x " +
                           std::to_string(fov.second));
  if (g.tile_size < 1 || g.tile_size > 4096) return InvalidArgument("fast targets: tile_size must lie in [1, 4096], got " + std::to_string(g.tile_size));
  if (g.min_rows_per_model < 1 || g.min_rows_per_model > (std::int64_t{1} << 30))
    return InvalidArgument("fast targets: min_rows_per_model must lie in [1, 2^30], got " + std::to_string(g.min_rows_per_model));
  for (size_t i = 0; i < g.pixels.size(); ++i) {
    if (g.pixels[i] < 0 || g.pixels[i] >= g.retina.pixel_count())
      return InvalidArgument("fast targets: pixels[" + std::to_string(i) + "] = " + std::to_string(g.pixels[i]) + " lies outside the " +
                             std::to_string(g.retina.width) + "x" + std::to_string(g.retina.height) + " retina");
    if (i > 0 && g.pixels[i] <= g.pixels[i - 1])
      return InvalidArgument("fast targets: pixels must be strictly ascending (pixels[" + std::to_string(i) + "])");
  }
  return Status::Ok();
}

std::uint64_t FastTargetRenderer::history_bytes(const Scene& scene, int channels) const {
  std::uint64_t bytes = 0;
  for (const ScenePlane& p : scene.planes)
    bytes += static_cast<std::uint64_t>(rows()) * static_cast<std::uint64_t>(channels + 1) * sizeof(float) + p.color.total() * p.color.elemSize() +
             p.alpha.total() * p.alpha.elemSize() +
             // its premultiplied channels, and an opaque plane's alpha of ones
             p.color.total() * static_cast<std::uint64_t>(channels + (p.alpha.empty() ? 1 : 0)) * sizeof(float);
  // A kept three-channel frame also holds its targets interleaved (interleaved_targets()).
  if (channels == 3) bytes += static_cast<std::uint64_t>(rows()) * 3 * sizeof(float);
  return bytes;
}

Result<std::unique_ptr<FastTargetRenderer>> FastTargetRenderer::create(FastTargetGeometry geometry) {
  FRO_RETURN_IF_ERROR(validate(geometry));
  return std::unique_ptr<FastTargetRenderer>(new FastTargetRenderer(std::move(geometry), true));
}

FastTargetRenderer::~FastTargetRenderer() = default;

FastTargetRenderer::FastTargetRenderer(FastTargetGeometry geometry, bool track_changes)
    : geometry_(std::move(geometry)), track_changes_(track_changes) {
  // A scene plane is one layer of its own, seen with the view's finest sampling (scene_samples, as
  // the traced targets): per-layer samples of the rig's stack (View::layer_samples) don't apply.
  for (View& v : geometry_.views)
    if (!v.layer_samples.empty()) {
      v.samples = scene_samples(v);
      v.layer_samples.clear();
    }
  pixels_ = geometry_.pixels.empty() ? all_pixels(geometry_.retina) : geometry_.pixels;
  for (size_t v = 0; v < geometry_.views.size(); ++v) {
    size_t f = 0;
    while (f < families_.size() && !same_chief_ray(geometry_.views[static_cast<size_t>(families_[f][0])], geometry_.views[v])) ++f;
    if (f == families_.size()) families_.emplace_back();
    families_[f].push_back(static_cast<int>(v));
    family_of_view_.push_back(static_cast<int>(f));
  }
  if (!track_changes_) return;
  // Rows by tile (a counting sort keeps each tile's rows ascending), non-empty tiles only.
  const int ts = geometry_.tile_size, W = geometry_.retina.width;
  const int tiles_x = (W + ts - 1) / ts, tiles_y = (geometry_.retina.height + ts - 1) / ts;
  std::vector<std::int64_t> count(static_cast<size_t>(tiles_x) * tiles_y + 1, 0);
  auto tile_of = [&](std::int32_t p) { return static_cast<size_t>((p / W) / ts) * tiles_x + static_cast<size_t>((p % W) / ts); };
  for (std::int32_t p : pixels_) ++count[tile_of(p) + 1];
  std::partial_sum(count.begin(), count.end(), count.begin());
  tile_rows_.resize(pixels_.size());
  std::vector<std::int64_t> fill(count.begin(), count.end() - 1);
  for (size_t r = 0; r < pixels_.size(); ++r) tile_rows_[static_cast<size_t>(fill[tile_of(pixels_[r])]++)] = static_cast<std::int32_t>(r);
  for (size_t t = 0; t + 1 < count.size(); ++t)
    if (count[t + 1] > count[t]) tiles_.push_back({count[t], count[t + 1]});
}

void FastTargetRenderer::reset() {
  changed_rows_.clear();
  planes_.clear();
  order_.clear();
  channels_ = 0;
  targets_.clear();
  interleaved_.clear();
}

Status FastTargetRenderer::prepare_plane(const ScenePlane& p, PlaneState* st) const {
  const auto fov = p.fov_deg.value_or(geometry_.default_fov_deg);
  st->depth_d = p.depth_d;
  st->sampling = {p.color.cols, p.color.rows, fov.first, fov.second};
  st->color_channels = p.color.channels();
  st->has_alpha = !p.alpha.empty();
  st->empty = all_transparent(p);
  if (!track_changes_) return Status::Ok();
  st->color = p.color.clone();
  st->alpha = p.alpha.empty() ? cv::Mat() : p.alpha.clone();
  const optics::Layer layer{p.depth_d, st->sampling};
  st->reach = 0;
  for (const View& v : geometry_.views) st->reach = std::max(st->reach, disk_blur_kernel(v, layer).half());
  // The plane pixels each tile's chief-ray taps read (the tap and its right and lower neighbours).
  const size_t T = tiles_.size();
  st->boxes.assign(families_.size() * T, Box{});
  const int W = geometry_.retina.width;
  for (size_t f = 0; f < families_.size(); ++f) {
    const PlaneMap pm = make_plane_map(geometry_.views[static_cast<size_t>(families_[f][0])], {0.0, 0.0}, geometry_.retina, p.depth_d, st->sampling);
    for (size_t t = 0; t < T; ++t) {
      Box& b = st->boxes[f * T + t];
      for (std::int64_t i = tiles_[t].begin; i < tiles_[t].end; ++i) {
        const std::int32_t px = pixels_[static_cast<size_t>(tile_rows_[static_cast<size_t>(i)])];
        double c, r;
        if (!pm.map(px % W, px / W, &c, &r)) continue;
        const BilinearTap tap = bilinear_tap(c, r, st->sampling.width, st->sampling.height);
        if (tap.index < 0) continue;
        const int row = tap.index / st->sampling.width, col = tap.index % st->sampling.width;
        const int row2 = row + (tap.step_y ? 1 : 0), col2 = col + (tap.step_x ? 1 : 0);
        if (b.empty()) b = {col, col2, row, row2};
        else b = {std::min(b.c0, col), std::max(b.c1, col2), std::min(b.r0, row), std::max(b.r1, row2)};
      }
    }
  }
  return Status::Ok();
}

Status FastTargetRenderer::render_plane(const ScenePlane& p, int channels, PlaneState* st,
                                        const std::vector<std::vector<std::int32_t>>* rows_of_family,
                                        const std::vector<char>* rows_changed) const {
  const std::int64_t R = rows_per_view(), rows = this->rows();
  // The plane's alpha, then its premultiplied channels (continuous, as the model reads them). A
  // stream keeps the premultiplied channels (and an opaque plane's alpha of ones) and recomputes only
  // the rows whose pixels changed. Why: the whole plane took 0.45-0.7 ms of a realtime frame's
  // 4.5 ms of incremental targets for the few rows the moving object changes.
  std::vector<cv::Mat> own;
  std::vector<cv::Mat>& premultiplied = track_changes_ ? st->premultiplied : own;
  const bool keep_rows = track_changes_ && rows_changed && st->premultiplied_current &&
                         premultiplied.size() == static_cast<size_t>(channels) && premultiplied[0].size() == p.color.size();
  if (!keep_rows) {
    premultiplied.clear();
    for (int c = 0; c < channels; ++c) premultiplied.emplace_back(p.color.size(), CV_32FC1);
  }
  if (p.alpha.empty() && st->opaque_alpha.size() != p.color.size()) st->opaque_alpha = cv::Mat(p.color.size(), CV_32FC1, cv::Scalar(1));
  const cv::Mat alpha = p.alpha.empty() ? st->opaque_alpha : p.alpha;
  std::vector<cv::Mat> images{alpha.isContinuous() ? alpha : alpha.clone()};
  images.insert(images.end(), premultiplied.begin(), premultiplied.end());  // headers: the same pixels
  premultiplied_channels(p.color, channels, images, keep_rows ? rows_changed : nullptr);
  st->premultiplied_current = track_changes_;
  if (!track_changes_) st->opaque_alpha.release();
  if (st->seen.size() != images.size()) st->seen.assign(images.size(), {});
  for (auto& s : st->seen)
    if (static_cast<std::int64_t>(s.size()) != rows) s.assign(static_cast<size_t>(rows), 0.f);
  ModelSetup base;
  base.stack.layers = {optics::Layer{st->depth_d, st->sampling}};
  base.retina = geometry_.retina;

  if (rows_of_family == nullptr) {  // every row: one model over every view
    ModelSetup setup = base;
    setup.views = geometry_.views;
    setup.kept_rows = pixels_;
    FRO_ASSIGN_OR_RETURN(std::unique_ptr<ForwardModel> model, make_forward_model(ModelKind::kFast, std::move(setup)));
    for (size_t m = 0; m < images.size(); ++m) model->apply(images[m].ptr<float>(), st->seen[m].data());
    return Status::Ok();
  }
  // The changed rows only, a model per piece of a family's rows (its views share their taps). The
  // pieces run side by side, each model small enough to run its own product serially. Families are
  // cut into pieces of about equal rows, two per thread, so that no thread is left with the last
  // family alone (a moving object changes rows in a few families: three families on two threads
  // left one of them idle for a third of the loop). Each row's values are the same whichever rows
  // a model keeps (the header says why), so the cut does not change them.
  const std::int64_t F = static_cast<std::int64_t>(families_.size());
  std::int64_t total = 0;
  for (const auto& rows_f : *rows_of_family) total += static_cast<std::int64_t>(rows_f.size());
  const std::int64_t threads = omp_get_max_threads();
  const std::int64_t piece_rows = std::max<std::int64_t>(geometry_.min_rows_per_model, (total + 2 * threads - 1) / (2 * threads));
  struct Piece {
    std::int64_t family, begin, end;  // (*rows_of_family)[family][begin, end)
  };
  std::vector<Piece> pieces;
  for (std::int64_t f = 0; f < F; ++f) {
    const std::int64_t n = static_cast<std::int64_t>((*rows_of_family)[static_cast<size_t>(f)].size());
    const std::int64_t k = (n + piece_rows - 1) / piece_rows;
    for (std::int64_t q = 0; q < k; ++q) pieces.push_back({f, q * n / k, (q + 1) * n / k});
  }
  std::vector<Status> status(pieces.size());
#pragma omp parallel for schedule(dynamic)
  for (std::int64_t q = 0; q < static_cast<std::int64_t>(pieces.size()); ++q) {
    const Piece& pc = pieces[static_cast<size_t>(q)];
    const std::int32_t* rows_f = (*rows_of_family)[static_cast<size_t>(pc.family)].data() + pc.begin;
    const std::int64_t n = pc.end - pc.begin;
    ModelSetup setup = base;
    for (int v : families_[static_cast<size_t>(pc.family)]) setup.views.push_back(geometry_.views[static_cast<size_t>(v)]);
    setup.kept_rows.reserve(static_cast<size_t>(n));
    for (std::int64_t i = 0; i < n; ++i) setup.kept_rows.push_back(pixels_[static_cast<size_t>(rows_f[i])]);
    auto model = make_forward_model(ModelKind::kFast, std::move(setup));
    if (!model.ok()) {
      status[static_cast<size_t>(q)] = model.status();
      continue;
    }
    std::vector<float> out(static_cast<size_t>((*model)->rows()));
    for (size_t m = 0; m < images.size(); ++m) {
      (*model)->apply(images[m].ptr<float>(), out.data());
      float* seen = st->seen[m].data();
      const std::vector<int>& views = families_[static_cast<size_t>(pc.family)];
      for (size_t k = 0; k < views.size(); ++k)
        for (std::int64_t i = 0; i < n; ++i) seen[views[k] * R + rows_f[i]] = out[static_cast<size_t>(static_cast<std::int64_t>(k) * n + i)];
    }
  }
  for (const Status& s : status) FRO_RETURN_IF_ERROR(s);
  return Status::Ok();
}

// The one compositing both paths run, so that a re-rendered row equals a fully rendered one: front
// to back, each plane adds its premultiplied colour times what the planes before it let through.
void FastTargetRenderer::composite_rows(const std::vector<RowRun>* runs, int channels, std::uint8_t* differs) {
  const std::int64_t rows = this->rows();
  std::vector<RowRun> all;
  if (!runs) {  // every row, in blocks for the threads
    for (std::int64_t g = 0; g < rows; g += 4096) all.push_back({g, std::min(rows, g + 4096)});
    runs = &all;
  }
  std::vector<const PlaneState*> visible;
  for (size_t i : order_)
    if (!planes_[i].empty) visible.push_back(&planes_[i]);
  float* t = targets_.data();
  float* interleaved = interleaved_.empty() ? nullptr : interleaved_.data();
  const std::int64_t n_runs = static_cast<std::int64_t>(runs->size());
  // Runs of consecutive rows, a block of them at a time with the planes outer: the inner loops over
  // rows vectorize, and each row still takes the same steps in the same order.
  constexpr std::int64_t kBlock = kCompositeBlock;
#pragma omp parallel for schedule(dynamic, 16) if (n_runs > 64)
  for (std::int64_t k = 0; k < n_runs; ++k) {
    const RowRun run = (*runs)[static_cast<size_t>(k)];
    for (std::int64_t g0 = run.begin; g0 < run.end; g0 += kBlock) {
      composite_block(visible, channels, rows, g0, std::min(kBlock, run.end - g0), t, interleaved, differs);
    }
  }
}

// Rows [g0, g0 + n) of composite_rows, n <= kCompositeBlock.
void FastTargetRenderer::composite_block(const std::vector<const PlaneState*>& visible, int channels, std::int64_t rows,
                                         std::int64_t g0, std::int64_t n, float* t, float* interleaved, std::uint8_t* differs) {
  float acc[3][kCompositeBlock] = {}, transmit[kCompositeBlock];
  std::uint8_t changed[kCompositeBlock] = {};  // with differs: some channel's bits changed
  std::fill(transmit, transmit + n, 1.f);
  // Eight rows at a time, written out: -O2's cost model leaves these loops scalar (most of a
  // stream's blocks are short runs), and they were a quarter of its incremental targets. The
  // scalar steps' operations, lane by lane.
  [[maybe_unused]] const std::int64_t n8 = n - n % 8;
  for (const PlaneState* pl : visible) {
    for (int c = 0; c < channels; ++c) {
      const float* seen = pl->seen[static_cast<size_t>(1 + c)].data() + g0;
      std::int64_t i = 0;
#ifdef __AVX2__
      for (; i < n8; i += 8)
        _mm256_storeu_ps(acc[c] + i, _mm256_fmadd_ps(_mm256_loadu_ps(transmit + i), _mm256_loadu_ps(seen + i), _mm256_loadu_ps(acc[c] + i)));
#endif
      for (; i < n; ++i) acc[c][i] = add_behind(acc[c][i], transmit[i], seen[i]);
    }
    const float* alpha_seen = pl->seen[0].data() + g0;
    std::int64_t i = 0;
#ifdef __AVX2__
    for (; i < n8; i += 8)
      _mm256_storeu_ps(transmit + i, _mm256_mul_ps(_mm256_loadu_ps(transmit + i),
                                                   _mm256_sub_ps(_mm256_set1_ps(1.f), clamp01(_mm256_loadu_ps(alpha_seen + i)))));
#endif
    for (; i < n; ++i) transmit[i] = let_through(transmit[i], alpha_seen[i]);
  }
  for (int c = 0; c < channels; ++c) {
    float* out = t + c * rows + g0;
    std::int64_t i = 0;
#ifdef __AVX2__
    for (; i < n8; i += 8) {
      const __m256 v = clamp01(_mm256_loadu_ps(acc[c] + i));
      if (differs) {
        // Bits, not values: -0 against +0 counts as a change, as the plane comparison does.
        const __m256i same = _mm256_cmpeq_epi32(_mm256_castps_si256(v), _mm256_loadu_si256(reinterpret_cast<const __m256i*>(out + i)));
        const int m = ~_mm256_movemask_ps(_mm256_castsi256_ps(same)) & 0xff;
        for (int k = 0; k < 8; ++k) changed[i + k] |= static_cast<std::uint8_t>((m >> k) & 1);
      }
      _mm256_storeu_ps(out + i, v);
    }
#endif
    for (; i < n; ++i) {
      const float v = std::clamp(acc[c][i], 0.f, 1.f);
      if (differs) changed[i] |= std::bit_cast<std::uint32_t>(v) != std::bit_cast<std::uint32_t>(out[i]);
      out[i] = v;
    }
  }
  if (differs) std::copy(changed, changed + n, differs + g0);
  if (!interleaved) return;
  std::int64_t i = 0;
#ifdef __AVX2__
  // Eight rows of three channels a, b, c to a0 b0 c0 a1 ... c7, three vectors of eight: each
  // vector's lanes from one permutation per channel, blended.
  if (channels == 3)
    for (; i < n8; i += 8) {
      const __m256 a = _mm256_loadu_ps(t + g0 + i), b = _mm256_loadu_ps(t + rows + g0 + i), c = _mm256_loadu_ps(t + 2 * rows + g0 + i);
      auto lanes = [](__m256 v, int l0, int l1, int l2, int l3, int l4, int l5, int l6, int l7) {
        return _mm256_permutevar8x32_ps(v, _mm256_setr_epi32(l0, l1, l2, l3, l4, l5, l6, l7));
      };
      float* out = interleaved + (g0 + i) * 3;
      _mm256_storeu_ps(out, _mm256_blend_ps(_mm256_blend_ps(lanes(a, 0, 0, 0, 1, 1, 1, 2, 2), lanes(b, 0, 0, 0, 0, 1, 1, 1, 2), 0x92),
                                            lanes(c, 0, 0, 0, 0, 0, 1, 1, 1), 0x24));
      _mm256_storeu_ps(out + 8, _mm256_blend_ps(_mm256_blend_ps(lanes(a, 3, 3, 3, 3, 4, 4, 4, 5), lanes(b, 3, 3, 3, 3, 3, 4, 4, 4), 0x24),
                                                lanes(c, 2, 2, 2, 3, 3, 3, 4, 4), 0x49));
      _mm256_storeu_ps(out + 16, _mm256_blend_ps(_mm256_blend_ps(lanes(a, 5, 5, 6, 6, 6, 7, 7, 7), lanes(b, 5, 5, 5, 6, 6, 6, 7, 7), 0x49),
                                                 lanes(c, 5, 5, 5, 5, 6, 6, 6, 7), 0x92));
    }
#endif
  for (; i < n; ++i)
    for (int c = 0; c < channels; ++c) interleaved[(g0 + i) * channels + c] = t[c * rows + g0 + i];
}

Result<FastTargetReport> FastTargetRenderer::render_full(const Scene& scene, int channels, std::string reason) {
  FastTargetReport rep;
  rep.full = true;
  rep.full_reason = std::move(reason);
  reset();
  std::vector<PlaneState> planes(scene.planes.size());
  for (size_t i = 0; i < scene.planes.size(); ++i) FRO_RETURN_IF_ERROR(prepare_plane(scene.planes[i], &planes[i]));
  std::vector<size_t> order(planes.size());
  std::iota(order.begin(), order.end(), 0);
  // Front to back: the nearest plane (largest diopter value) first; equal depths keep scene order.
  std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) { return planes[a].depth_d > planes[b].depth_d; });
  const std::int64_t rows = this->rows();
  std::vector<float> targets(static_cast<size_t>(rows * channels), 0.f);
  if (track_changes_) {
    for (size_t i = 0; i < scene.planes.size(); ++i)
      if (!planes[i].empty) FRO_RETURN_IF_ERROR(render_plane(scene.planes[i], channels, &planes[i], nullptr));
    planes_ = std::move(planes);
    order_ = std::move(order);
    targets_ = std::move(targets);
    if (channels == 3) interleaved_.resize(targets_.size());  // written in full by composite_rows
    composite_rows(nullptr, channels);
  } else {
    // One frame: plane by plane, so that only one plane's contribution is held at a time (a
    // many-slice RGB-D scene would hold slices x (channels + 1) x rows floats otherwise). The same
    // per-row arithmetic as composite_rows, in the same order.
    std::vector<float> transmit(static_cast<size_t>(rows), 1.f);
    for (size_t i : order) {
      PlaneState& st = planes[i];
      if (st.empty) continue;
      FRO_RETURN_IF_ERROR(render_plane(scene.planes[i], channels, &st, nullptr));
      for (int c = 0; c < channels; ++c) {
        float* t = targets.data() + static_cast<std::int64_t>(c) * rows;
        const float* seen = st.seen[static_cast<size_t>(1 + c)].data();
#pragma omp parallel for if (rows > 65536)
        for (std::int64_t r = 0; r < rows; ++r) t[r] = add_behind(t[r], transmit[static_cast<size_t>(r)], seen[r]);
      }
      const float* alpha_seen = st.seen[0].data();
#pragma omp parallel for if (rows > 65536)
      for (std::int64_t r = 0; r < rows; ++r) transmit[static_cast<size_t>(r)] = let_through(transmit[static_cast<size_t>(r)], alpha_seen[r]);
      st.seen.clear();
    }
    for (float& v : targets) v = std::clamp(v, 0.f, 1.f);
    targets_ = std::move(targets);
  }
  channels_ = channels;
  rep.planes = static_cast<int>(scene.planes.size());
  rep.planes_changed = rep.planes;
  rep.tiles_total = static_cast<std::int64_t>(tiles_.size() * geometry_.views.size());
  rep.tiles_rendered = rep.tiles_total;
  rep.rows_total = rep.rows_rendered = rows;
  return rep;
}

Result<std::vector<float>> FastTargetRenderer::render_once(const Scene& scene, FastTargetGeometry geometry, int channels) {
  if (channels != 1 && channels != 3) return InvalidArgument("fast targets: channels must be 1 or 3, got " + std::to_string(channels));
  FRO_RETURN_IF_ERROR(validate(geometry));
  FastTargetRenderer r(std::move(geometry), false);
  FRO_RETURN_IF_ERROR(r.render_full(scene, channels, "one frame").status());
  return std::move(r.targets_);
}

Result<FastTargetReport> FastTargetRenderer::render(const Scene& scene, int channels) {
  const double t0 = now_s();
  if (channels != 1 && channels != 3) return InvalidArgument("fast targets: channels must be 1 or 3, got " + std::to_string(channels));
  auto finish = [&](Result<FastTargetReport> r) -> Result<FastTargetReport> {
    if (!r.ok()) {
      reset();  // a half-updated frame is not a base for the next one
      return r;
    }
    r->seconds = now_s() - t0;
    return r;
  };

  // What forces a full render.
  std::string reason;
  if (channels_ == 0) reason = "first frame";
  else if (channels != channels_) reason = "channel count changed from " + std::to_string(channels_) + " to " + std::to_string(channels);
  else if (scene.planes.size() != planes_.size())
    reason = "plane count changed from " + std::to_string(planes_.size()) + " to " + std::to_string(scene.planes.size());
  for (size_t i = 0; reason.empty() && i < scene.planes.size(); ++i) {
    const ScenePlane& p = scene.planes[i];
    const PlaneState& st = planes_[i];
    const auto fov = p.fov_deg.value_or(geometry_.default_fov_deg);
    const std::string name = "plane " + std::to_string(i) + "'s ";
    if (p.depth_d != st.depth_d) reason = name + "depth changed";
    else if (p.color.cols != st.sampling.width || p.color.rows != st.sampling.height) reason = name + "size changed";
    else if (fov.first != st.sampling.fov_x_deg || fov.second != st.sampling.fov_y_deg) reason = name + "field of view changed";
    else if (p.color.channels() != st.color_channels) reason = name + "channel count changed";
    else if (p.color.type() != st.color.type() || (!p.alpha.empty() && (p.alpha.type() != CV_32FC1 || p.alpha.size() != p.color.size())))
      reason = name + "image type changed";
    else if (p.alpha.empty() != !st.has_alpha) reason = name + "alpha appeared or went";
  }
  if (!reason.empty()) {
    FRO_RETURN_IF_ERROR(validate(scene));
    const std::uint64_t history = history_bytes(scene, channels);
    if (history > geometry_.max_history_bytes) {
      // Too much to keep: this frame in full, plane by plane, and the next one too.
      track_changes_ = false;
      Result<FastTargetReport> r = render_full(scene, channels, reason + "; keeping the frame would take " + std::to_string(history >> 20) +
                                                                    " MiB, over max_history_bytes: every frame renders in full");
      track_changes_ = true;
      channels_ = 0;
      return finish(std::move(r));
    }
    return finish(render_full(scene, channels, std::move(reason)));
  }

  FastTargetReport rep;
  rep.full = false;
  rep.planes = static_cast<int>(planes_.size());
  const size_t T = tiles_.size(), F = families_.size();
  rep.tiles_total = static_cast<std::int64_t>(T * geometry_.views.size());
  rep.rows_total = rows();
  std::vector<char> tile_dirty(F * T, 0);  // [family * T + tile]: composite again
  // First what changed, for every plane, touching nothing: a refused frame leaves the base intact.
  struct Change {
    bool skip = true, toggled = false, now_empty = false;
    cv::Mat mask;                  // CV_8UC1: 1 where the pixel changed
    std::vector<char> row_changed;  // per plane row: 1 where its bytes changed (its premultiplied row is recomputed)
  };
  std::vector<Change> changes(scene.planes.size());
  for (size_t i = 0; i < scene.planes.size(); ++i) {
    const ScenePlane& p = scene.planes[i];
    const PlaneState& st = planes_[i];
    Change& ch = changes[i];
    ch.mask = cv::Mat(p.color.size(), CV_8UC1, cv::Scalar(0));
    ch.row_changed.assign(static_cast<size_t>(p.color.rows), 0);
    std::int64_t changed_pixels = 0;
    bool any_alpha = !st.has_alpha;
    bool in_range = mark_changes(p.color, st.color, ch.mask, ch.row_changed, &changed_pixels, nullptr);
    if (st.has_alpha) in_range = mark_changes(p.alpha, st.alpha, ch.mask, ch.row_changed, &changed_pixels, &any_alpha) && in_range;
    if (!in_range) {  // validate() names the plane and the values
      const Status v = validate(scene);
      return v.ok() ? InternalError("fast targets: a value outside [0, 1] that validate() accepts") : v;
    }
    ch.now_empty = !any_alpha;
    ch.toggled = st.empty != ch.now_empty;
    ch.skip = (st.empty && ch.now_empty) || (!ch.toggled && changed_pixels == 0);  // empty both times: nothing either way
  }
  for (size_t i = 0; i < scene.planes.size(); ++i) {
    if (changes[i].skip) continue;
    const ScenePlane& p = scene.planes[i];
    PlaneState& st = planes_[i];
    const bool toggled = changes[i].toggled, now_empty = changes[i].now_empty;
    const cv::Mat& changed = changes[i].mask;
    ++rep.planes_changed;
    // Which tiles read a changed pixel through the blur (an integral image answers per box).
    cv::Mat integral;
    if (!toggled) cv::integral(changed, integral, CV_32S);
    auto box_changed = [&](const Box& b) {
      if (b.empty()) return false;
      if (toggled) return true;
      const int c0 = std::max(0, b.c0 - st.reach), c1 = std::min(st.sampling.width - 1, b.c1 + st.reach);
      const int r0 = std::max(0, b.r0 - st.reach), r1 = std::min(st.sampling.height - 1, b.r1 + st.reach);
      const std::int32_t sum = integral.at<std::int32_t>(r1 + 1, c1 + 1) - integral.at<std::int32_t>(r0, c1 + 1) -
                               integral.at<std::int32_t>(r1 + 1, c0) + integral.at<std::int32_t>(r0, c0);
      return sum > 0;
    };
    std::vector<std::vector<std::int32_t>> rows_of_family(F);
    for (size_t f = 0; f < F; ++f) {
      for (size_t t = 0; t < T; ++t) {
        if (!box_changed(st.boxes[f * T + t])) continue;
        tile_dirty[f * T + t] = 1;
        rows_of_family[f].insert(rows_of_family[f].end(), tile_rows_.begin() + tiles_[t].begin, tile_rows_.begin() + tiles_[t].end);
      }
      std::sort(rows_of_family[f].begin(), rows_of_family[f].end());  // the model keeps ascending pixels
    }
    st.empty = now_empty;
    p.color.copyTo(st.color);  // into the kept buffers: same size and type
    if (st.has_alpha) p.alpha.copyTo(st.alpha);
    if (!now_empty) {
      if (toggled) st.seen.clear();  // rows it did not render since it vanished read nothing of it: zero
      const Status s = render_plane(p, channels, &st, &rows_of_family, &changes[i].row_changed);
      if (!s.ok()) return finish(s);
    } else {
      st.premultiplied_current = false;  // its pixels moved on without it
    }
  }
  // The re-rendered tiles' rows of every view, as runs of consecutive rows (a tile's pixels on one
  // retinal row are consecutive kept pixels).
  std::vector<RowRun> runs;
  const std::int64_t R = rows_per_view();
  for (size_t f = 0; f < F; ++f)
    for (size_t t = 0; t < T; ++t) {
      if (!tile_dirty[f * T + t]) continue;
      for (int v : families_[f]) {
        ++rep.tiles_rendered;
        for (std::int64_t i = tiles_[t].begin; i < tiles_[t].end; ++i) {
          const std::int64_t g = v * R + tile_rows_[static_cast<size_t>(i)];
          if (!runs.empty() && runs.back().end == g) ++runs.back().end;
          else runs.push_back({g, g + 1});
        }
        rep.rows_rendered += tiles_[t].end - tiles_[t].begin;
      }
    }
  row_differs_.resize(static_cast<size_t>(rows()));  // written on the runs' rows, read only there
  composite_rows(&runs, channels, row_differs_.data());
  // The runs come family by family and tile by tile; the changed rows are those of them whose
  // bits changed, in ascending order.
  std::sort(runs.begin(), runs.end(), [](const RowRun& a, const RowRun& b) { return a.begin < b.begin; });
  changed_rows_.clear();
  for (const RowRun& run : runs)
    for (std::int64_t g = run.begin; g < run.end; ++g) {
      if (!row_differs_[static_cast<size_t>(g)]) continue;
      if (!changed_rows_.empty() && changed_rows_.back().end >= g) changed_rows_.back().end = std::max(changed_rows_.back().end, g + 1);
      else changed_rows_.push_back({g, g + 1});
    }
  return finish(rep);
}

}  // namespace fro::solver::detail
