// The fast model's speed paths (touched-span blur, compact taps with a zero pixel, filter2D for
// large kernels, the scratch pool) against the plain formulation it replaced, written out here from
// the public pieces: per view and layer cv::filter2D with the disk kernel, then BilinearTap warps
// (sample_bilinear / splat_bilinear). Equal to float precision, and bit-identical across thread
// counts and calls.
#include <gtest/gtest.h>

#include <omp.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <thread>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "solver/forward_model.h"
#include "solver/problem.h"
#include "solver/ray_geometry.h"
#include "test_util.h"

namespace fro::solver {
namespace {

using testing::random_vector;

cv::Mat kernel_mat(const detail::DiskKernel& k) {
  cv::Mat m(k.size, k.size, CV_32FC1);
  std::copy(k.weights.begin(), k.weights.end(), m.ptr<float>());
  return m;
}

cv::Mat reference_blur(const cv::Mat& src, const detail::DiskKernel& dk, bool adjoint) {
  cv::Mat k = kernel_mat(dk), out;
  if (adjoint) cv::flip(k, k, -1);
  cv::filter2D(src, out, CV_32F, k, cv::Point(-1, -1), 0, cv::BORDER_CONSTANT);
  return out;
}

std::vector<std::int32_t> kept(const ModelSetup& s) { return s.kept_rows.empty() ? detail::all_pixels(s.retina) : s.kept_rows; }

std::vector<detail::BilinearTap> chief_taps(const ModelSetup& s, int v, size_t j, const std::vector<std::int32_t>& rows) {
  const auto& ls = s.stack.layers[j].sampling;
  const detail::PlaneMap pm = detail::make_plane_map(s.views[v], {0, 0}, s.retina, s.stack.layers[j].depth_d, ls);
  std::vector<detail::BilinearTap> taps;
  for (std::int32_t p : rows) {
    double c, r;
    taps.push_back(pm.map(p % s.retina.width, p / s.retina.width, &c, &r) ? detail::bilinear_tap(c, r, ls.width, ls.height)
                                                                          : detail::BilinearTap{});
  }
  return taps;
}

std::vector<float> reference_apply(const ModelSetup& s, const std::vector<float>& x) {
  const auto rows = kept(s);
  std::vector<float> y(rows.size() * s.views.size(), 0.f);
  for (size_t v = 0; v < s.views.size(); ++v) {
    std::int64_t off = 0;
    for (size_t j = 0; j < s.stack.layers.size(); ++j) {
      const auto& ls = s.stack.layers[j].sampling;
      const cv::Mat xj(ls.height, ls.width, CV_32FC1, const_cast<float*>(x.data() + off));
      const cv::Mat b = reference_blur(xj, detail::disk_blur_kernel(s.views[v], s.stack.layers[j]), false);
      const auto taps = chief_taps(s, static_cast<int>(v), j, rows);
      for (size_t r = 0; r < rows.size(); ++r) y[v * rows.size() + r] += detail::sample_bilinear(b.ptr<float>(), taps[r]);
      off += ls.pixel_count();
    }
  }
  return y;
}

std::vector<float> reference_adjoint(const ModelSetup& s, const std::vector<float>& y) {
  const auto rows = kept(s);
  std::vector<float> x;
  for (size_t j = 0; j < s.stack.layers.size(); ++j) {
    const auto& ls = s.stack.layers[j].sampling;
    cv::Mat xj = cv::Mat::zeros(ls.height, ls.width, CV_32FC1);
    for (size_t v = 0; v < s.views.size(); ++v) {
      cv::Mat acc = cv::Mat::zeros(ls.height, ls.width, CV_32FC1);
      const auto taps = chief_taps(s, static_cast<int>(v), j, rows);
      for (size_t r = 0; r < rows.size(); ++r) detail::splat_bilinear(acc.ptr<float>(), taps[r], y[v * rows.size() + r]);
      xj += reference_blur(acc, detail::disk_blur_kernel(s.views[v], s.stack.layers[j]), true);
    }
    x.insert(x.end(), xj.ptr<float>(), xj.ptr<float>() + xj.total());
  }
  return x;
}

// max |a - b| / max |b|.
double relative_max_difference(const std::vector<float>& a, const std::vector<float>& b) {
  double d = 0, m = 0;
  for (size_t i = 0; i < a.size(); ++i) d = std::max(d, std::abs(static_cast<double>(a[i]) - b[i])), m = std::max(m, std::abs(static_cast<double>(b[i])));
  return m > 0 ? d / m : d;
}

ModelSetup setup_of(optics::LayerStack stack, optics::ImageSampling retina, const optics::ViewerModel& eye,
                    const std::vector<double>& focal, const std::vector<optics::Gaze>& gazes, int samples, bool step) {
  ModelSetup s;
  s.stack = std::move(stack);
  s.retina = retina;
  for (double f : focal)
    for (const auto& g : gazes) s.views.push_back(eye_view(eye, g, f, samples));
  if (step) {
    const auto w = retinal_weights(retina, WeightKind::kStep, {});
    for (size_t i = 0; i < w.size(); ++i)
      if (w[i] > 0) s.kept_rows.push_back(static_cast<std::int32_t>(i));
  }
  return s;
}

void expect_matches_reference(const ModelSetup& s, const char* what) {
  auto P = make_forward_model(ModelKind::kFast, s);
  ASSERT_TRUE(P.ok()) << P.status().to_string();
  const auto x = random_vector(static_cast<size_t>((*P)->cols()), 3);
  const auto y = random_vector(static_cast<size_t>((*P)->rows()), 4);
  std::vector<float> px(y.size()), pty(x.size());
  (*P)->apply(x.data(), px.data());
  (*P)->adjoint(y.data(), pty.data());
  EXPECT_LT(relative_max_difference(px, reference_apply(s, x)), 2e-6) << what << ": apply";
  EXPECT_LT(relative_max_difference(pty, reference_adjoint(s, y)), 2e-6) << what << ": adjoint";
}

const std::vector<optics::Gaze> kGazes = ProblemSpec::horizontal_gazes(-10, 10, 10);

TEST(FastModelSpeedPathsTest, MatchesTheFilter2DAndTapFormulationAllRows) {
  expect_matches_reference(setup_of(optics::LayerStack::with_depths({1.6, 0.4}, {64, 32, 38, 19}), {64, 32, 38, 19},
                                    optics::ViewerModel::paper_eye(), {0.4, 1.0, 1.6}, kGazes, 3, false),
                           "3x3 samples, all rows");
}

TEST(FastModelSpeedPathsTest, MatchesItWithStepWeightsAndElevenSamples) {
  // Step weights keep the foveae only: the blur runs on part of each layer.
  expect_matches_reference(setup_of(optics::LayerStack::with_depths({1.0, 0.4}, {140, 70, 38, 19}), {240, 120, 38, 19},
                                    optics::ViewerModel::paper_eye(), {0.4, 0.7, 1.0}, kGazes, 11, true),
                           "11x11 samples, step weights");
}

TEST(FastModelSpeedPathsTest, MatchesItWhereRaysLeaveThePanel) {
  // A retina wider than the panels and a gaze of 25 deg: many taps fall outside (the zero pixel).
  expect_matches_reference(setup_of(optics::LayerStack::with_depths({1.6, 0.4}, {64, 32, 38, 19}), {80, 40, 60, 30},
                                    optics::ViewerModel::paper_eye(), {0.7}, {{-25, 0}, {0, 8}, {25, 0}}, 5, false),
                           "rays beyond the panel");
}

TEST(FastModelSpeedPathsTest, MatchesItForLargeKernelsThroughFilter2D) {
  optics::ViewerModel eye = optics::ViewerModel::paper_eye();
  eye.pupil_radius_m = 0.08;  // an unphysical blur (~13 px), so that the kernels exceed the direct path's limit
  const ModelSetup s = setup_of(optics::LayerStack::with_depths({1.6, 0.4}, {96, 48, 38, 19}), {96, 48, 38, 19}, eye,
                                {0.4, 1.6}, kGazes, 15, true);
  const detail::DiskKernel k = detail::disk_blur_kernel(s.views.front(), s.stack.layers.front());
  const auto nonzero = std::count_if(k.weights.begin(), k.weights.end(), [](float w) { return w != 0.f; });
  ASSERT_GT(static_cast<size_t>(nonzero), detail::kFastModelMaxDirectTaps) << "the case must take the filter2D path";
  expect_matches_reference(s, "filter2D kernels mixed with 1x1");
}

TEST(FastModelSpeedPathsTest, MatchesItOnOnePixelHighAndWideLayers) {
  optics::LayerStack stack;
  stack.layers = {{1.6, {64, 1, 38, 19}}, {0.4, {1, 32, 38, 19}}};
  expect_matches_reference(setup_of(stack, {64, 32, 38, 19}, optics::ViewerModel::paper_eye(), {0.4, 1.0}, kGazes, 3, false),
                           "one-pixel layers");
}

// "Parallel" prefix: the solver_threads ctest entry (label "threads", the TSan stage) runs Parallel*.
TEST(ParallelFastModelTest, IdenticalAcrossThreadCountsCallsAndConcurrentCallers) {
  // 240x120 retina, 9 views, all rows: above the 32768-row threshold of the parallel paths.
  const ModelSetup s = setup_of(optics::LayerStack::with_depths({1.0, 0.4}, {140, 70, 38, 19}), {240, 120, 38, 19},
                                optics::ViewerModel::paper_eye(), {0.4, 0.7, 1.0}, kGazes, 5, false);
  auto P = make_forward_model(ModelKind::kFast, s);
  ASSERT_TRUE(P.ok());
  const ForwardModel& m = **P;
  ASSERT_GT(m.rows(), 32768);
  const auto x = random_vector(static_cast<size_t>(m.cols()), 5), y = random_vector(static_cast<size_t>(m.rows()), 6);
  auto run = [&](int threads, std::vector<float>* px, std::vector<float>* pty) {
    omp_set_num_threads(threads);
    px->assign(y.size(), -1.f);
    pty->assign(x.size(), -1.f);  // overwritten in full
    m.apply(x.data(), px->data());
    m.adjoint(y.data(), pty->data());
  };
  std::vector<float> a1, b1, a2, b2, a3, b3;
  run(1, &a1, &b1);
  run(2, &a2, &b2);
  run(2, &a3, &b3);
  omp_set_num_threads(omp_get_num_procs());
  EXPECT_EQ(a1, a2);
  EXPECT_EQ(b1, b2);
  EXPECT_EQ(a2, a3);
  EXPECT_EQ(b2, b3);
  EXPECT_LT(relative_max_difference(a1, reference_apply(s, x)), 2e-6);
  EXPECT_LT(relative_max_difference(b1, reference_adjoint(s, y)), 2e-6);
  // Two callers at once each borrow their own scratch.
  std::vector<float> c1(y.size()), c2(y.size()), d1(x.size()), d2(x.size());
  std::thread t1([&] { m.apply(x.data(), c1.data()), m.adjoint(y.data(), d1.data()); });
  std::thread t2([&] { m.apply(x.data(), c2.data()), m.adjoint(y.data(), d2.data()); });
  t1.join();
  t2.join();
  EXPECT_EQ(c1, a1);
  EXPECT_EQ(c2, a1);
  EXPECT_EQ(d1, b1);
  EXPECT_EQ(d2, b1);
}

// 240x120 retina (above the parallel paths' threshold), 12 views with gazes up and down: the rows of
// the families' warp items start on different layer rows.
ModelSetup gazes_up_and_down_setup() {
  const std::vector<optics::Gaze> gazes{{-10, 6}, {0, -6}, {10, 0}, {0, 6}};
  return setup_of(optics::LayerStack::with_depths({1.0, 0.4}, {140, 70, 38, 19}), {240, 120, 38, 19}, optics::ViewerModel::paper_eye(),
                  {0.4, 0.7, 1.0}, gazes, 5, false);
}

// The apply blurs, in each run of warp items, the layer rows the run reads just before its warps
// read them, into the images of the thread that takes the run (FastModel::apply_over). A row it
// failed to blur would keep what the last product left there: a second product with other layers
// then differs from the same product on a fresh model. Gazes up and down: a run's items then start
// on different layer rows (the first item of a run is not the one that reads the highest row).
TEST(ParallelFastModelTest, EveryProductBlursAllTheRowsItsWarpsRead) {
  const ModelSetup s = gazes_up_and_down_setup();
  auto used = make_forward_model(ModelKind::kFast, s);
  ASSERT_TRUE(used.ok());
  ASSERT_GT((*used)->rows(), 32768);
  const auto x1 = random_vector(static_cast<size_t>((*used)->cols()), 11), x2 = random_vector(static_cast<size_t>((*used)->cols()), 12);
  for (int threads : {2, 3}) {
    omp_set_num_threads(threads);
    std::vector<float> first(static_cast<size_t>((*used)->rows())), second(first.size()), fresh(first.size());
    (*used)->apply(x1.data(), first.data());
    (*used)->apply(x2.data(), second.data());
    auto other = make_forward_model(ModelKind::kFast, s);
    ASSERT_TRUE(other.ok());
    (*other)->apply(x2.data(), fresh.data());
    EXPECT_EQ(second, fresh) << threads << " threads";
    EXPECT_LT(relative_max_difference(second, reference_apply(s, x2)), 2e-6) << threads << " threads";
  }
  omp_set_num_threads(omp_get_num_procs());
}

// With at most as many threads as layers, each thread splats and correlates whole layers and
// correlates a row as soon as its splats are done (FastModel::adjoint_in_runs); with more threads the
// groups of a layer are split and the adjoint splats everything first. Both splat in the plan's
// order, so every thread count gives the same bits, grey and colour.
TEST(ParallelFastModelTest, TheAdjointHasTheSameBitsForEveryThreadCount) {
  const ModelSetup s = gazes_up_and_down_setup();
  auto P = make_forward_model(ModelKind::kFast, s);
  ASSERT_TRUE(P.ok());
  ASSERT_GT((*P)->rows(), 32768);
  for (int C : {1, 3}) {
    const auto y = random_vector(static_cast<size_t>((*P)->rows() * C), 13);
    std::vector<std::vector<float>> out;
    for (int threads : {1, 2, 3, 4}) {
      omp_set_num_threads(threads);
      out.emplace_back(static_cast<size_t>((*P)->cols() * C), -1.f);
      (*P)->adjoint_channels(y.data(), out.back().data(), C);
    }
    for (size_t k = 1; k < out.size(); ++k) {
      EXPECT_EQ(out[k], out[0]) << C << " channels, " << k + 1 << " threads";
    }
    if (C == 1) {
      EXPECT_LT(relative_max_difference(out[0], reference_adjoint(s, y)), 2e-6);
    }
  }
  omp_set_num_threads(omp_get_num_procs());
}

}  // namespace
}  // namespace fro::solver
