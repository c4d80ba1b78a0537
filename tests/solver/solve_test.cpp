// Solvers, methods and the stability-at-the-extremes list of issue 3.
#include <gtest/gtest.h>

#include <limits>

#include "solver/baseline/bench_scenes.h"
#include "solver/metrics.h"
#include "solver/render.h"
#include "solver/solve.h"
#include "test_util.h"

namespace fro::solver {
namespace {

using testing::plane_scene;
using testing::small_spec;

SolveOptions quick(int iters = 10) {
  SolveOptions o;
  o.iterations = iters;
  return o;
}

bool in_unit_range(const std::vector<cv::Mat>& layers) {
  for (const auto& l : layers) {
    double lo, hi;
    cv::minMaxLoc(l.reshape(1), &lo, &hi);
    if (!(lo >= 0 && hi <= 1)) return false;
  }
  return true;
}

TEST(SolveTest, SartLowersTheResidualMonotonicallyFromAZeroStart) {
  SolveOptions o = quick(15);
  o.start = StartKind::kZero;
  auto r = solve(plane_scene(), small_spec(), o);
  ASSERT_TRUE(r.ok()) << r.status().to_string();
  const auto& h = r->summary.residual_history;
  ASSERT_EQ(h.size(), 16u);
  EXPECT_LT(h.back(), 0.5 * h.front());
  for (size_t i = 1; i < h.size(); ++i) EXPECT_LE(h[i], h[i - 1] * (1 + 1e-6)) << i;
  EXPECT_TRUE(in_unit_range(r->layers));
  EXPECT_EQ(r->summary.termination, Termination::kIterationLimit);
  EXPECT_EQ(r->layers.size(), 2u);
  EXPECT_EQ(r->layers[0].type(), CV_32FC1);
}

TEST(SolveTest, FistaReachesALowerResidualThanSartInTheSameIterations) {
  SolveOptions s = quick(30), f = quick(30);
  s.start = f.start = StartKind::kZero;
  f.solver = SolverKind::kFista;
  auto rs = solve(plane_scene(), small_spec(), s), rf = solve(plane_scene(), small_spec(), f);
  ASSERT_TRUE(rs.ok() && rf.ok());
  EXPECT_LT(rf->summary.residual_history.back(), rs->summary.residual_history.back());
  EXPECT_TRUE(in_unit_range(rf->layers));
}

TEST(SolveTest, FastModelSolvesToo) {
  SolveOptions o = quick(10);
  o.model = ModelKind::kFast;
  o.start = StartKind::kZero;
  auto r = solve(plane_scene(), small_spec(), o);
  ASSERT_TRUE(r.ok());
  EXPECT_LT(r->summary.residual_history.back(), r->summary.residual_history.front());
}

TEST(SolveTest, BlendPutsAPlaneAtALayerDepthOnThatLayerOnly) {
  auto r = linear_blend(plane_scene(1.6), small_spec().stack);
  ASSERT_TRUE(r.ok());
  EXPECT_GT(cv::norm((*r)[0], cv::NORM_L1), 0);
  EXPECT_EQ(cv::norm((*r)[1], cv::NORM_INF), 0);
  // Halfway in diopters: an even split.
  auto h = linear_blend(plane_scene(1.0), small_spec().stack);
  ASSERT_TRUE(h.ok());
  EXPECT_NEAR(cv::norm((*h)[0], cv::NORM_L1), cv::norm((*h)[1], cv::NORM_L1), 1e-3 * cv::norm((*h)[0], cv::NORM_L1));
}

TEST(SolveTest, ColourScenesSolvePerChannelAndGreyOnce) {
  auto c = solve(plane_scene(1.0, 64, 32, 3), small_spec(), quick(3));
  ASSERT_TRUE(c.ok());
  EXPECT_EQ(c->summary.channels, 3);
  EXPECT_EQ(c->layers[0].type(), CV_32FC3);
  auto g = solve(plane_scene(), small_spec(), quick(3));
  ASSERT_TRUE(g.ok());
  EXPECT_EQ(g->summary.channels, 1);
}

TEST(SolveTest, RoUsesOneGazeAndLfsPinholes) {
  SolveOptions ro = quick(3);
  ro.method = Method::kRo;
  auto r = solve(plane_scene(), small_spec(), ro);
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->summary.views, 3);  // 3 focal depths x 1 gaze
  SolveOptions lfs = quick(3);
  lfs.method = Method::kLfs;
  lfs.lfs_views_per_side = 3;
  auto l = solve(plane_scene(), small_spec(), lfs);
  ASSERT_TRUE(l.ok());
  EXPECT_EQ(l->summary.views, 9);
}

TEST(SolveTest, WarmStartWithNoIterationsReturnsTheStart) {
  auto first = solve(plane_scene(), small_spec(), quick(5));
  ASSERT_TRUE(first.ok());
  auto solver = Solver::create(small_spec(), quick(0));
  ASSERT_TRUE(solver.ok());
  auto again = (*solver)->solve(plane_scene(), &first->layers);
  ASSERT_TRUE(again.ok());
  EXPECT_EQ(again->summary.start, "warm");
  EXPECT_EQ(cv::norm(again->layers[0], first->layers[0], cv::NORM_INF), 0);
  // And a warm start continues from where the first solve ended.
  auto more = Solver::create(small_spec(), quick(1));
  auto cont = (*more)->solve(plane_scene(), &first->layers);
  ASSERT_TRUE(cont.ok());
  EXPECT_NEAR(cont->summary.residual_history.front(), first->summary.residual_history.back(), 1e-6);
}

// A warm start is clamped into [0, 1] as it is read, and one holding NaN is refused naming the layer.
TEST(SolveTest, AWarmStartIsClampedAndANonFiniteOneRefused) {
  auto solver = Solver::create(small_spec(), quick(0));
  ASSERT_TRUE(solver.ok());
  auto first = (*solver)->solve(plane_scene());
  ASSERT_TRUE(first.ok());
  std::vector<cv::Mat> wild = {first->layers[0] * 3 - 1, first->layers[1].clone()};
  auto clamped = (*solver)->solve(plane_scene(), &wild);
  ASSERT_TRUE(clamped.ok()) << clamped.status().to_string();
  double lo, hi;
  cv::minMaxLoc(clamped->layers[0], &lo, &hi);
  EXPECT_GE(lo, 0.0);
  EXPECT_LE(hi, 1.0);
  EXPECT_LT(lo, 1e-9);  // the start went below 0 somewhere, and was clamped there
  cv::Mat want = cv::max(cv::min(wild[0], 1.0), 0.0);
  EXPECT_EQ(cv::norm(clamped->layers[0], want, cv::NORM_INF), 0.0);
  std::vector<cv::Mat> bad = {first->layers[0].clone(), first->layers[1].clone()};
  bad[1].at<float>(3, 4) = std::numeric_limits<float>::quiet_NaN();
  auto refused = (*solver)->solve(plane_scene(), &bad);
  ASSERT_FALSE(refused.ok());
  EXPECT_EQ(refused.status().code(), ErrorCode::kInvalidArgument);
  EXPECT_NE(refused.status().message().find("warm_start: layer 1"), std::string::npos) << refused.status().to_string();
}

TEST(SolveTest, CancelEndsTheSolveAsData) {
  SolveOptions o = quick(50);
  int calls = 0;
  o.cancel = [&] { return ++calls > 3; };
  auto r = solve(plane_scene(), small_spec(), o);
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->summary.termination, Termination::kCancelled);
  EXPECT_EQ(r->summary.iterations, 3);
}

TEST(SolveTest, RefusesBadOptionsNamingTheField) {
  SolveOptions o;
  o.relaxation = 2.5;
  auto r = solve(plane_scene(), small_spec(), o);
  EXPECT_EQ(r.status().code(), ErrorCode::kInvalidArgument);
  EXPECT_NE(r.status().message().find("relaxation"), std::string::npos);
  o = SolveOptions{};
  o.start = StartKind::kWarm;
  EXPECT_NE(solve(plane_scene(), small_spec(), o).status().message().find("warm"), std::string::npos);
  ProblemSpec s = small_spec();
  s.gazes = {{95, 0}};
  EXPECT_EQ(solve(plane_scene(), s, quick()).status().code(), ErrorCode::kOutOfRange);
}

// The prior (SolveOptions::prior_weight): with step weights, the layer pixels only the rim of the
// foveas sees have tiny column sums, so plain SART's steps 1/c drive them to the bounds, and the
// periphery of every gaze pays (docs/REPRODUCTION.md). A small prior holds them at the start.
TEST(SolveTest, PriorHoldsTheRimPixelsOfStepWeightsAndKeepsTheFovea) {
  ProblemSpec spec = small_spec();
  spec.stack = optics::LayerStack::with_depths({1.6, 0.4}, {96, 48, 38.0, 19.0});
  spec.retina = {160, 80, 38.0, 19.0};
  spec.weights = WeightKind::kStep;
  spec.pupil_samples = 5;
  const Scene scene = plane_scene(1.0, 96, 48);
  SolveOptions plain = quick(100), prior = quick(100);
  prior.prior_weight = 0.1;
  auto rp = solve(scene, spec, plain), rq = solve(scene, spec, prior);
  ASSERT_TRUE(rp.ok() && rq.ok()) << rp.status().to_string() << rq.status().to_string();
  auto mp = evaluate_layers(rp->layers, scene, spec, 5), mq = evaluate_layers(rq->layers, scene, spec, 5);
  ASSERT_TRUE(mp.ok() && mq.ok());
  // The whole image (every gaze's periphery) gains; the foveas keep what plain SART gave them.
  EXPECT_GT(mq->worst_gaze_fpsnr_db, mp->worst_gaze_fpsnr_db + 2.0)
      << mq->worst_gaze_fpsnr_db << " against " << mp->worst_gaze_fpsnr_db;
  EXPECT_GT(mq->worst_gaze_fpsnr_central_db, mp->worst_gaze_fpsnr_central_db - 0.6)
      << mq->worst_gaze_fpsnr_central_db << " against " << mp->worst_gaze_fpsnr_central_db;
  // Plain SART pushes more layer pixels onto the bounds than SART with the prior.
  auto at_bounds = [](const std::vector<cv::Mat>& layers) {
    int n = 0;
    for (const auto& l : layers) n += cv::countNonZero(l <= 1e-6) + cv::countNonZero(l >= 1 - 1e-6);
    return n;
  };
  EXPECT_LT(at_bounds(rq->layers), at_bounds(rp->layers));
  // A prior that dominates every column sum keeps the start.
  SolveOptions held = quick(20);
  held.prior_weight = 1e6;
  auto rh = solve(scene, spec, held);
  auto start = linear_blend(scene, spec.stack);
  ASSERT_TRUE(rh.ok() && start.ok());
  for (size_t j = 0; j < start->size(); ++j) EXPECT_LT(cv::norm((*start)[j], rh->layers[j], cv::NORM_INF), 1e-3) << j;
}

TEST(SolveTest, RefusesABadPriorWeightNamingIt) {
  for (double bad : {-0.1, std::nan("")}) {
    SolveOptions o = quick();
    o.prior_weight = bad;
    auto r = solve(plane_scene(), small_spec(), o);
    EXPECT_EQ(r.status().code(), ErrorCode::kInvalidArgument) << bad;
    EXPECT_NE(r.status().message().find("prior_weight"), std::string::npos) << r.status().to_string();
  }
}

TEST(SolveTest, MinRowWeightDropsTheLowWeightRowsOfAcuityWeightsOnly) {
  ProblemSpec spec = small_spec();
  spec.weights = WeightKind::kAcuity;
  const std::vector<float> w = retinal_weights(spec.retina, spec.weights, spec.weight_params);
  const float floor = 0.05f;
  std::int64_t above = 0;
  for (float x : w) above += x >= floor;
  ASSERT_GT(above, 0);
  ASSERT_LT(above, static_cast<std::int64_t>(w.size()) / 2) << "the floor must drop most rows for the test to mean anything";
  const SolveOptions o = quick(5);
  auto all = solve(plane_scene(), spec, o);
  ASSERT_TRUE(all.ok()) << all.status().to_string();
  spec.weight_params.min_row_weight = floor;
  auto kept = solve(plane_scene(), spec, o);
  ASSERT_TRUE(kept.ok()) << kept.status().to_string();
  const std::int64_t views = all->summary.views;
  EXPECT_EQ(all->summary.rows, static_cast<std::int64_t>(w.size()) * views);
  EXPECT_EQ(kept->summary.rows, above * views);
  // The estimate before building knows the smaller problem too.
  auto est_all = estimate_memory(small_spec(), o, 1);
  ProblemSpec floored = small_spec();
  floored.weights = WeightKind::kAcuity;
  floored.weight_params.min_row_weight = floor;
  auto est_kept = estimate_memory(floored, o, 1);
  ASSERT_TRUE(est_all.ok() && est_kept.ok());
  EXPECT_LT(est_kept->targets_bytes, est_all->targets_bytes);
  // The fovea's rows still decide the layers: the central error stays close to the full problem's
  // (the metrics weigh every row, whatever the floor).
  auto m_all = evaluate_layers(all->layers, plane_scene(), spec, 3), m_kept = evaluate_layers(kept->layers, plane_scene(), spec, 3);
  ASSERT_TRUE(m_all.ok() && m_kept.ok());
  EXPECT_NEAR(m_kept->worst_gaze_fpsnr_central_db, m_all->worst_gaze_fpsnr_central_db, 1.0);
}

TEST(SolveTest, RefusesABadMinRowWeightNamingIt) {
  for (double bad : {-0.1, 1.0, std::nan("")}) {
    ProblemSpec spec = small_spec();
    spec.weight_params.min_row_weight = bad;
    auto r = solve(plane_scene(), spec, quick());
    EXPECT_EQ(r.status().code(), ErrorCode::kInvalidArgument) << bad;
    EXPECT_NE(r.status().message().find("min_row_weight"), std::string::npos) << r.status().to_string();
  }
}

// A small stream: an object moving over a textured plane for 4 frames, seen with step weights
// through the fast model with fast targets.
Result<std::vector<Scene>> moving_object_frames() {
  return baseline::moving_object_sequence(baseline::SceneGeometry{64, 32, {38.0, 19.0}, false, 2}, 1.0, 0.4, 0.05, 1.0, 4);
}
ProblemSpec stream_spec() {
  ProblemSpec spec = small_spec();
  spec.weights = WeightKind::kStep;
  spec.weight_params.fovea_half_angle_deg = 8;
  return spec;
}
SolveOptions stream_options() {
  SolveOptions o = quick(3);
  o.model = ModelKind::kFast;
  o.targets = TargetKind::kFast;
  return o;
}

TEST(SolveTest, AStreamOfFastTargetsSolvesAsFreshSolversDoAndRendersOnlyTheChangedTiles) {
  auto frames = moving_object_frames();
  ASSERT_TRUE(frames.ok()) << frames.status().to_string();
  const ProblemSpec spec = stream_spec();
  const SolveOptions o = stream_options();
  auto stream = Solver::create(spec, o);
  ASSERT_TRUE(stream.ok()) << stream.status().to_string();
  std::vector<cv::Mat> warm;
  for (size_t f = 0; f < frames->size(); ++f) {
    auto streamed = (*stream)->solve((*frames)[f], f == 0 ? nullptr : &warm);
    auto fresh_solver = Solver::create(spec, o);
    ASSERT_TRUE(streamed.ok() && fresh_solver.ok());
    auto fresh = (*fresh_solver)->solve((*frames)[f], f == 0 ? nullptr : &warm);
    ASSERT_TRUE(fresh.ok());
    for (size_t j = 0; j < fresh->layers.size(); ++j)
      EXPECT_EQ(cv::norm(streamed->layers[j], fresh->layers[j], cv::NORM_INF), 0.0) << "frame " << f << ", layer " << j;
    // The renderer starts with the second solve (its first frame is rendered in full); from the
    // third on, a small moving object leaves most tiles untouched.
    if (f >= 2) EXPECT_LT(streamed->summary.targets_tile_fraction, 0.8) << "frame " << f;
    else EXPECT_EQ(streamed->summary.targets_tile_fraction, 1.0) << "frame " << f;
    warm = streamed->layers;
  }
}

// A colour stream keeps the last frame's targets transposed and copies only the rows an incremental
// render changed; a frame rendered but never solved (render_targets() alone) must not let the next
// solve patch from a copy two renders old.
TEST(SolveTest, AStreamsTargetsStayTheRenderersWhenAFrameIsRenderedButNotSolved) {
  // The object moves far enough in 8 frames that frame 1's place is outside frame 6's and 7's tiles.
  auto frames = baseline::moving_object_sequence(baseline::SceneGeometry{64, 32, {38.0, 19.0}, false, 2}, 1.0, 0.4, 0.05, 1.0, 8);
  ASSERT_TRUE(frames.ok()) << frames.status().to_string();
  ASSERT_EQ((*frames)[0].channels(), 3);
  const ProblemSpec spec = stream_spec();
  const SolveOptions o = stream_options();
  auto stream = Solver::create(spec, o);
  ASSERT_TRUE(stream.ok()) << stream.status().to_string();
  auto f0 = (*stream)->solve((*frames)[0]);
  ASSERT_TRUE(f0.ok());
  auto f1 = (*stream)->solve((*frames)[1], &f0->layers);  // the renderer's first frame, in full
  ASSERT_TRUE(f1.ok());
  ASSERT_TRUE((*stream)->render_targets((*frames)[7]).ok());  // rendered, never solved
  auto rendered = (*stream)->render_targets((*frames)[6]);
  ASSERT_TRUE(rendered.ok()) << rendered.status().to_string();
  ASSERT_FALSE(rendered->full);  // incremental: only frame 7 -> 6's rows are new
  auto streamed = (*stream)->solve((*frames)[6], &f1->layers, /*targets_rendered=*/true);
  auto fresh_solver = Solver::create(spec, o);
  ASSERT_TRUE(streamed.ok() && fresh_solver.ok());
  auto fresh = (*fresh_solver)->solve((*frames)[6], &f1->layers);
  ASSERT_TRUE(fresh.ok());
  for (size_t j = 0; j < fresh->layers.size(); ++j)
    EXPECT_EQ(cv::norm(streamed->layers[j], fresh->layers[j], cv::NORM_INF), 0.0) << "layer " << j;
}

// skip_unchanged: a warm frame updates only the layer pixels its changed target rows see. What
// does not change keeps the start's bits; with every row refreshed the block is the whole problem
// and the layers are the plain stream's, bit for bit; a solve that can't take a block says why.
TEST(SolveTest, SkipUnchangedUpdatesOnlyTheBlockAndIsThePlainStreamWhenTheBlockIsEverything) {
  auto frames = moving_object_frames();
  ASSERT_TRUE(frames.ok()) << frames.status().to_string();
  const ProblemSpec spec = stream_spec();
  const SolveOptions o = stream_options();
  SolveOptions skip = o;
  skip.skip_unchanged = true;
  skip.settle_frames = 1;
  skip.refresh_share = 0;
  SolveOptions everything = skip;
  everything.refresh_share = 1;
  auto plain = Solver::create(spec, o), blocks = Solver::create(spec, skip), whole = Solver::create(spec, everything);
  ASSERT_TRUE(plain.ok() && blocks.ok() && whole.ok());
  std::vector<cv::Mat> warm_plain, warm_blocks, warm_whole;
  for (size_t f = 0; f < frames->size(); ++f) {
    SCOPED_TRACE("frame " + std::to_string(f));
    const Scene& scene = (*frames)[f];
    auto p = (*plain)->solve(scene, f == 0 ? nullptr : &warm_plain);
    auto b = (*blocks)->solve(scene, f == 0 ? nullptr : &warm_blocks);
    auto w = (*whole)->solve(scene, f == 0 ? nullptr : &warm_whole);
    ASSERT_TRUE(p.ok() && b.ok() && w.ok());
    if (f == 0) {
      // The first frame has no warm start: everything, and the reason.
      EXPECT_FALSE(b->summary.block_update);
      EXPECT_NE(b->summary.block_refused.find("no warm start"), std::string::npos) << b->summary.block_refused;
      EXPECT_FALSE(p->summary.block_update);
      EXPECT_TRUE(p->summary.block_refused.empty());
    } else {
      ASSERT_TRUE(b->summary.block_update) << b->summary.block_refused;
      EXPECT_GT(b->summary.block_cols, 0);
      EXPECT_LT(b->summary.block_cols, b->summary.cols);
      EXPECT_LT(b->summary.block_rows, b->summary.rows);
      // Only the block's layer pixels moved: at most block_cols of them (times the channels), and some did.
      std::int64_t moved = 0;
      for (size_t j = 0; j < b->layers.size(); ++j) {
        cv::Mat diff;
        cv::compare(b->layers[j].reshape(1), warm_blocks[j].reshape(1), diff, cv::CMP_NE);
        moved += cv::countNonZero(diff);
      }
      EXPECT_GT(moved, 0);
      EXPECT_LE(moved, b->summary.block_cols * b->summary.channels);
      EXPECT_LT(b->summary.residual_history.back(), b->summary.residual_history.front());
      // Every row refreshed: the block is the whole problem, and the plain stream's layers.
      ASSERT_TRUE(w->summary.block_update);
      for (size_t j = 0; j < p->layers.size(); ++j) EXPECT_EQ(cv::norm(w->layers[j], p->layers[j], cv::NORM_INF), 0.0) << "layer " << j;
    }
    warm_plain = p->layers, warm_blocks = b->layers, warm_whole = w->layers;
  }
  // A frame that changes nothing (the last one again) keeps the layers as they were.
  auto again = (*blocks)->solve(frames->back(), &warm_blocks);
  ASSERT_TRUE(again.ok());
  EXPECT_TRUE(again->summary.block_update);
  EXPECT_EQ(again->summary.block_rows, 0);
  for (size_t j = 0; j < again->layers.size(); ++j) EXPECT_EQ(cv::norm(again->layers[j], warm_blocks[j], cv::NORM_INF), 0.0);
}

// skip_unchanged's block rows: a changed row stays in the blocks of settle_frames frames, then
// leaves; with a refresh share, a frame that changes nothing still refreshes that share of the
// rows, and the share moves on from frame to frame.
TEST(SolveTest, SkipUnchangedKeepsChangedRowsForSettleFramesAndRefreshesAShare) {
  auto frames = moving_object_frames();
  ASSERT_TRUE(frames.ok()) << frames.status().to_string();
  const ProblemSpec spec = stream_spec();
  SolveOptions o = stream_options();
  o.skip_unchanged = true;
  o.refresh_share = 0;
  o.settle_frames = 3;
  auto settling = Solver::create(spec, o);
  o.settle_frames = 1;
  o.refresh_share = 0.25;
  auto refreshing = Solver::create(spec, o);
  ASSERT_TRUE(settling.ok() && refreshing.ok());
  std::vector<cv::Mat> warm_s, warm_r;
  auto step = [&](Solver& solver, const Scene& scene, std::vector<cv::Mat>& warm) -> SolveSummary {
    auto r = solver.solve(scene, warm.empty() ? nullptr : &warm);
    EXPECT_TRUE(r.ok()) << r.status().to_string();
    if (!r.ok()) return {};
    warm = r->layers;
    return r->summary;
  };
  for (const Scene& scene : *frames) step(**settling, scene, warm_s), step(**refreshing, scene, warm_r);
  // The last frame again, four times: nothing changes any more.
  std::vector<std::int64_t> settle_rows, refresh_rows;
  std::vector<std::vector<cv::Mat>> refreshed_layers{warm_r};
  for (int k = 0; k < 4; ++k) {
    settle_rows.push_back(step(**settling, frames->back(), warm_s).block_rows);
    const SolveSummary r = step(**refreshing, frames->back(), warm_r);
    EXPECT_TRUE(r.block_update) << r.block_refused;
    refresh_rows.push_back(r.block_rows);
    refreshed_layers.push_back(warm_r);
  }
  // The last two frames' changes stay for two frames, then the block is empty.
  EXPECT_GT(settle_rows[0], 0);
  EXPECT_GT(settle_rows[1], 0);
  EXPECT_LE(settle_rows[1], settle_rows[0]);  // the frame before the last one's changes left
  EXPECT_EQ(settle_rows[2], 0);
  EXPECT_EQ(settle_rows[3], 0);
  // A quarter of the rows each frame (and what sees their columns); which quarter is
  // BlockRowCycle's test's.
  for (int k = 0; k < 4; ++k) {
    SCOPED_TRACE("still frame " + std::to_string(k));
    EXPECT_GE(refresh_rows[static_cast<size_t>(k)], (*refreshing)->model()->rows() / 4);
    EXPECT_LT(refresh_rows[static_cast<size_t>(k)], (*refreshing)->model()->rows());
    double moved = 0;
    for (size_t j = 0; j < warm_r.size(); ++j)
      moved += cv::norm(refreshed_layers[static_cast<size_t>(k + 1)][j], refreshed_layers[static_cast<size_t>(k)][j], cv::NORM_L1);
    EXPECT_GT(moved, 0.0);  // the refreshed rows keep converging
  }
}

std::string runs_of(const std::vector<IndexRange>& runs) {
  std::string out;
  for (const IndexRange& r : runs) out += "[" + std::to_string(r.begin) + "," + std::to_string(r.end) + ")";
  return out;
}

// The rows of the block frames, frame after frame: 2 views of 10 rows, a refresh share of 3 rows.
TEST(BlockRowCycleTest, UnitesTheSettlingChangesAndTheNextRefreshShare) {
  detail::BlockRowCycle cycle;
  auto next = [&](std::vector<IndexRange> changed) { return runs_of(cycle.next(changed, 10, 2, 2, 0.3)); };
  EXPECT_EQ(next({{4, 6}}), "[0,3)[4,6)[10,13)");
  EXPECT_EQ(next({}), "[3,6)[13,16)");               // the last frame's change, the next share
  EXPECT_EQ(next({{15, 17}}), "[6,9)[15,19)");        // [4, 6) has settled
  EXPECT_EQ(next({}), "[0,2)[9,12)[15,17)[19,20)");  // the share wraps at the view's end
  EXPECT_EQ(next({{0, 20}}), "[0,20)");
  detail::BlockRowCycle only_changes;
  EXPECT_EQ(runs_of(only_changes.next({{2, 3}, {3, 5}, {8, 9}}, 10, 2, 1, 0.0)), "[2,5)[8,9)");  // adjacent runs join
  EXPECT_EQ(runs_of(only_changes.next({}, 10, 2, 1, 0.0)), "");
}

TEST(SolveTest, SkipUnchangedSaysWhyASolveUpdatedEverything) {
  ProblemSpec spec = small_spec();
  const Scene scene = plane_scene(0.7);
  SolveOptions o = quick(2);
  o.skip_unchanged = true;
  struct Case {
    ModelKind model;
    TargetKind targets;
    SolverKind solver;
    const char* says;
  };
  for (const Case& c : {Case{ModelKind::kFast, TargetKind::kExact, SolverKind::kSart, "traced"},
                        Case{ModelKind::kFast, TargetKind::kFast, SolverKind::kFista, "fista"},
                        Case{ModelKind::kExact, TargetKind::kFast, SolverKind::kSart, "no block products"}}) {
    o.model = c.model, o.targets = c.targets, o.solver = c.solver;
    auto stream = Solver::create(spec, o);
    ASSERT_TRUE(stream.ok());
    auto first = (*stream)->solve(scene);
    ASSERT_TRUE(first.ok());
    auto second = (*stream)->solve(scene, &first->layers);
    ASSERT_TRUE(second.ok());
    EXPECT_FALSE(second->summary.block_update) << c.says;
    EXPECT_NE(second->summary.block_refused.find(c.says), std::string::npos) << second->summary.block_refused;
  }
  o.settle_frames = 0;
  EXPECT_EQ(Solver::create(spec, o).status().code(), ErrorCode::kInvalidArgument);
  o.settle_frames = 8;
  o.refresh_share = 1.5;
  auto bad = Solver::create(spec, o);
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("refresh_share"), std::string::npos);
}

// An object on black: `channels` channels of texture in a w x h patch at (x, y) of a 64 x 32 plane.
Scene object_on_black(int x, int y, int w, int h, int channels) {
  cv::Mat img = cv::Mat::zeros(32, 64, CV_MAKETYPE(CV_32F, channels));
  testing::texture(w, h, 5, channels).copyTo(img(cv::Rect(x, y, w, h)));
  return Scene::single_plane(img, 0.7);
}

// skip_empty: a solve of an object on black updates only what the lit rows see, and its layers
// are the full solve's bit for bit (SolveOptions::skip_empty says why), in grey and in colour, from
// the blend and from a warm start whose object has moved away (its old light is lit too).
TEST(SolveTest, SkipEmptyGivesTheFullSolvesLayersOnAFractionOfTheRows) {
  for (int channels : {1, 3}) {
    SCOPED_TRACE(std::to_string(channels) + " channels");
    ProblemSpec spec = small_spec();
    SolveOptions full = quick(4);
    full.model = ModelKind::kFast;
    SolveOptions skip = full;
    skip.skip_empty = true;
    const Scene first = object_on_black(6, 10, 12, 8, channels), moved = object_on_black(40, 6, 10, 10, channels);
    auto a = solve(first, spec, full), b = solve(first, spec, skip);
    ASSERT_TRUE(a.ok() && b.ok()) << a.status().to_string() << b.status().to_string();
    ASSERT_TRUE(b->summary.block_update) << b->summary.block_refused;
    EXPECT_EQ(b->summary.block_from, "lit rows");
    EXPECT_GT(b->summary.block_rows, 0);
    EXPECT_LT(b->summary.block_rows, b->summary.rows / 2);
    EXPECT_LT(b->summary.block_cols, b->summary.cols / 2);
    EXPECT_FALSE(a->summary.block_update);
    for (size_t j = 0; j < a->layers.size(); ++j) EXPECT_EQ(cv::norm(a->layers[j], b->layers[j], cv::NORM_INF), 0.0) << "layer " << j;
    EXPECT_LT(b->summary.residual_history.back(), b->summary.residual_history.front());
    // The next frame, warm from the first: the old object's light must go too.
    SolveOptions warm_full = full, warm_skip = skip;
    warm_full.start = warm_skip.start = StartKind::kWarm;
    warm_full.warm_start = warm_skip.warm_start = a->layers;
    auto c = solve(moved, spec, warm_full), d = solve(moved, spec, warm_skip);
    ASSERT_TRUE(c.ok() && d.ok());
    ASSERT_TRUE(d->summary.block_update) << d->summary.block_refused;
    for (size_t j = 0; j < c->layers.size(); ++j) EXPECT_EQ(cv::norm(c->layers[j], d->layers[j], cv::NORM_INF), 0.0) << "layer " << j;
  }
}

TEST(SolveTest, SkipEmptySaysWhyASolveUpdatedEverything) {
  ProblemSpec spec = small_spec();
  SolveOptions o = quick(2);
  o.model = ModelKind::kFast;
  o.skip_empty = true;
  // A texture over the whole field lights every row of the straight-ahead gaze.
  ProblemSpec ahead = spec;
  ahead.gazes = {optics::Gaze{0, 0}};
  auto lit = solve(plane_scene(0.7), ahead, o);
  ASSERT_TRUE(lit.ok());
  EXPECT_FALSE(lit->summary.block_update) << lit->summary.block_rows << " of " << lit->summary.rows;
  EXPECT_NE(lit->summary.block_refused.find("every row is lit"), std::string::npos) << lit->summary.block_refused;
  const Scene small = object_on_black(6, 10, 12, 8, 1);
  o.model = ModelKind::kExact;
  auto exact = solve(small, spec, o);
  ASSERT_TRUE(exact.ok());
  EXPECT_FALSE(exact->summary.block_update);
  EXPECT_NE(exact->summary.block_refused.find("no block products"), std::string::npos) << exact->summary.block_refused;
  o.model = ModelKind::kFast;
  o.solver = SolverKind::kFista;
  auto fista = solve(small, spec, o);
  ASSERT_TRUE(fista.ok());
  EXPECT_FALSE(fista->summary.block_update);
  EXPECT_NE(fista->summary.block_refused.find("fista"), std::string::npos) << fista->summary.block_refused;
}

// A solve warm-started from the layers the previous solve ended on begins with that solve's last
// product; any other start computes its own. Both must give what a fresh solver gives.
TEST(SolveTest, AWarmStartReusesTheLastProductOnlyForTheLayersItBelongsTo) {
  for (SolverKind kind : {SolverKind::kSart, SolverKind::kFista}) {
    SCOPED_TRACE(to_string(kind));
    ProblemSpec spec = small_spec();
    SolveOptions o = quick(3);
    o.model = ModelKind::kFast;
    o.solver = kind;
    const Scene scene = plane_scene(0.7);
    auto stream = Solver::create(spec, o);
    ASSERT_TRUE(stream.ok()) << stream.status().to_string();
    auto first = (*stream)->solve(scene);
    ASSERT_TRUE(first.ok()) << first.status().to_string();
    std::vector<cv::Mat> nudged;
    for (const cv::Mat& l : first->layers) nudged.push_back(cv::min(l + 0.01, 1.0));
    for (const std::vector<cv::Mat>* start : {&first->layers, &nudged}) {
      const std::vector<cv::Mat> warm = *start;  // the stream's next solve replaces nothing the caller holds
      auto streamed = (*stream)->solve(scene, &warm);
      auto fresh_solver = Solver::create(spec, o);
      ASSERT_TRUE(streamed.ok() && fresh_solver.ok());
      auto fresh = (*fresh_solver)->solve(scene, &warm);
      ASSERT_TRUE(fresh.ok());
      const bool same_start = start == &first->layers;
      ASSERT_FALSE(streamed->summary.residual_history.empty());
      EXPECT_EQ(streamed->summary.residual_history, fresh->summary.residual_history) << (same_start ? "reused" : "nudged");
      for (size_t j = 0; j < fresh->layers.size(); ++j)
        EXPECT_EQ(cv::norm(streamed->layers[j], fresh->layers[j], cv::NORM_INF), 0.0) << (same_start ? "reused" : "nudged") << ", layer " << j;
      // The start's residual is the previous solve's last one when the start is its end.
      if (same_start) {
        EXPECT_EQ(streamed->summary.residual_history.front(), first->summary.residual_history.back());
      }
      EXPECT_EQ(streamed->summary.start_product_reused, same_start);
      EXPECT_FALSE(fresh->summary.start_product_reused);
    }
  }
}

// --- Stability at the extremes -------------------------------------------------------------

TEST(ExtremesTest, LayersAtTheSameDepthStayBoundedAndConverge) {
  ProblemSpec s = small_spec(1.0, 1.0);  // singular: both layers see the same thing
  SolveOptions o = quick(40);
  o.start = StartKind::kZero;
  for (SolverKind k : {SolverKind::kSart, SolverKind::kFista}) {
    o.solver = k;
    auto r = solve(plane_scene(1.0), s, o);
    ASSERT_TRUE(r.ok()) << r.status().to_string();
    EXPECT_TRUE(in_unit_range(r->layers));
    const auto& h = r->summary.residual_history;
    EXPECT_LT(h.back(), 0.2 * h.front()) << to_string(k);
    EXPECT_TRUE(std::isfinite(h.back()));
  }
}

TEST(ExtremesTest, FocusFarOutsideTheLayers) {
  ProblemSpec s = small_spec();
  s.focal_depths_d = {0.0, 20.0};  // infinity and 5 cm
  auto r = solve(plane_scene(), s, quick(5));
  ASSERT_TRUE(r.ok()) << r.status().to_string();
  EXPECT_TRUE(in_unit_range(r->layers));
  for (double h : r->summary.residual_history) EXPECT_TRUE(std::isfinite(h));
}

TEST(ExtremesTest, PinholePupil) {
  ProblemSpec s = small_spec();
  s.eye.pupil_radius_m = 0;
  for (ModelKind m : {ModelKind::kExact, ModelKind::kFast}) {
    SolveOptions o = quick(5);
    o.model = m;
    auto r = solve(plane_scene(), s, o);
    ASSERT_TRUE(r.ok()) << r.status().to_string();
    EXPECT_TRUE(in_unit_range(r->layers));
  }
  // A pinhole sees no defocus: the retinal image does not change with focus.
  auto layers = linear_blend(plane_scene(), s.stack);
  auto a = render_retina(*layers, s.stack, s.eye, {0, 0}, 0.4, s.retina, 5);
  auto b = render_retina(*layers, s.stack, s.eye, {0, 0}, 1.6, s.retina, 5);
  EXPECT_LT(cv::norm(*a, *b, cv::NORM_INF), 1e-6);
}

TEST(ExtremesTest, AllZeroAndAllOneTargets) {
  for (float v : {0.f, 1.f}) {
    Scene scene = Scene::single_plane(cv::Mat(32, 64, CV_32FC1, cv::Scalar(v)), 1.0);
    SolveOptions o = quick(15);
    o.start = StartKind::kHalf;
    o.solver = SolverKind::kFista;
    auto r = solve(scene, small_spec(), o);
    ASSERT_TRUE(r.ok()) << r.status().to_string();
    EXPECT_TRUE(in_unit_range(r->layers));
    if (v == 0.f) {
      EXPECT_LT(cv::norm(r->layers[0], cv::NORM_INF), 1e-4);  // driven to the lower bound
    }
    // All-one: the two layers must sum to one (centre pixel), however they share it.
    if (v == 1.f) {
      auto img = render_retina(r->layers, small_spec().stack, small_spec().eye, {0, 0}, 1.0, small_spec().retina, 3);
      EXPECT_NEAR(img->at<float>(16, 32), 1.0f, 0.02f);
    }
  }
}

TEST(ExtremesTest, AllWeightsZeroIsAClearError) {
  ProblemSpec s = small_spec();
  s.weights = WeightKind::kStep;
  s.retina = {2, 2, 38, 19};               // pixel centres 4.8 deg and more off-axis
  s.weight_params.fovea_half_angle_deg = 1; // so no pixel lies in the fovea
  auto r = solve(plane_scene(), s, quick());
  EXPECT_EQ(r.status().code(), ErrorCode::kInvalidArgument);
  EXPECT_NE(r.status().message().find("weight zero"), std::string::npos) << r.status().message();
}

TEST(ExtremesTest, OnePixelImages) {
  ProblemSpec s = small_spec();
  s.stack = optics::LayerStack::with_depths({1.6, 0.4}, {1, 1, 38, 19});
  s.retina = {1, 1, 38, 19};
  Scene scene = Scene::single_plane(cv::Mat(1, 1, CV_32FC1, cv::Scalar(0.6)), 1.0);
  for (ModelKind m : {ModelKind::kExact, ModelKind::kFast}) {
    SolveOptions o = quick(50);
    o.model = m;
    o.start = StartKind::kZero;
    auto r = solve(scene, s, o);
    ASSERT_TRUE(r.ok()) << r.status().to_string();
    const float sum = r->layers[0].at<float>(0, 0) + r->layers[1].at<float>(0, 0);
    EXPECT_NEAR(sum, 0.6f, 0.02f) << to_string(m);
  }
}

TEST(ExtremesTest, ImagesTooLargeForMemoryAreRefusedBeforeAllocation) {
  ProblemSpec s = small_spec();
  s.stack = optics::LayerStack::with_depths({1.6, 0.4}, {40000, 20000, 38, 19});
  s.retina = {40000, 20000, 38, 19};
  s.memory_budget_bytes = std::uint64_t{2} << 30;
  auto r = solve(plane_scene(), s, quick());
  EXPECT_EQ(r.status().code(), ErrorCode::kResourceExhausted);
  EXPECT_NE(r.status().message().find("memory budget"), std::string::npos) << r.status().message();
  auto c = Solver::create(s, quick());
  EXPECT_EQ(c.status().code(), ErrorCode::kResourceExhausted);
  // Beyond 32-bit indices: refused by validate() itself.
  s.retina = {70000, 70000, 38, 19};
  EXPECT_EQ(validate(s).code(), ErrorCode::kResourceExhausted);
}

}  // namespace
}  // namespace fro::solver
