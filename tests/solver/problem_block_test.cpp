// Block products (ForwardModel::make_block / apply_block / adjoint_block): on the block they are the
// full products bit for bit, the block's rows hold every row that sees one of its columns, and the
// changed rows see nothing outside its columns. Those are the facts the block-coordinate SART of a
// stream relies on (solver/solve.cpp).
#include <gtest/gtest.h>

#include <omp.h>

#include <cstring>
#include <vector>

#include "solver/forward_model.h"
#include "solver/problem.h"
#include "test_util.h"

namespace fro::solver {
namespace {

using testing::random_vector;

ModelSetup block_setup(int retina_w, int retina_h, int layer_w, int layer_h, bool step, int samples = 3) {
  ModelSetup s;
  s.stack = optics::LayerStack::with_depths({1.0, 0.4}, {layer_w, layer_h, 38, 19});
  s.retina = {retina_w, retina_h, 38, 19};
  for (double f : {0.4, 0.7, 1.0})
    for (const auto& g : ProblemSpec::horizontal_gazes(-10, 10, 10)) s.views.push_back(eye_view(optics::ViewerModel::paper_eye(), g, f, samples));
  if (step) {
    const auto w = retinal_weights(s.retina, WeightKind::kStep, {});
    for (size_t i = 0; i < w.size(); ++i)
      if (w[i] > 0) s.kept_rows.push_back(static_cast<std::int32_t>(i));
  }
  return s;
}

bool same_bits(float a, float b) { return std::memcmp(&a, &b, sizeof a) == 0; }

std::vector<char> row_mask(const std::vector<IndexRange>& ranges, std::int64_t n) {
  std::vector<char> m(static_cast<size_t>(n), 0);
  for (const IndexRange& r : ranges) std::fill(m.begin() + r.begin, m.begin() + r.end, 1);
  return m;
}

// Every fact of a block, for C channels.
void expect_block_facts(const ForwardModel& P, const std::vector<IndexRange>& changed, int C) {
  auto made = P.make_block(changed);
  ASSERT_TRUE(made.ok()) << made.status().to_string();
  const ProblemBlock& b = **made;
  const std::int64_t rows = P.rows(), cols = P.cols();
  ASSERT_GT(b.row_count(), 0);
  ASSERT_GT(b.column_count(), 0);
  EXPECT_LT(b.row_count(), rows) << "a small change should not reach every row";
  EXPECT_LT(b.column_count(), cols);
  const std::vector<char> in_rows = row_mask(b.rows, rows), in_cols = row_mask(b.columns, cols), is_changed = row_mask(changed, rows);
  const std::vector<float> sees = P.row_sums();  // 0: the row's ray leaves the panels, it sees nothing
  for (std::int64_t r = 0; r < rows; ++r) {
    if (is_changed[static_cast<size_t>(r)] && sees[static_cast<size_t>(r)] > 0) {
      ASSERT_TRUE(in_rows[static_cast<size_t>(r)]) << "changed row " << r << " is not in the block";
    }
  }

  const std::vector<float> x = random_vector(static_cast<size_t>(cols * C), 11), y = random_vector(static_cast<size_t>(rows * C), 12);
  std::vector<float> px(y.size()), pty(x.size());
  P.apply_channels(x.data(), px.data(), C);
  P.adjoint_channels(y.data(), pty.data(), C);

  // apply_block: the full product's bits on the block's rows, nothing written elsewhere.
  std::vector<float> bx(y.size(), -7.f);
  P.apply_block(b, x.data(), bx.data(), C);
  for (std::int64_t e = 0; e < rows * C; ++e) {
    if (in_rows[static_cast<size_t>(e / C)]) {
      ASSERT_TRUE(same_bits(bx[e], px[e])) << "apply_block, value " << e;
    } else {
      ASSERT_EQ(bx[e], -7.f) << "apply_block wrote row " << e / C << " outside the block";
    }
  }
  // adjoint_block: the full adjoint's bits on the block's columns, reading y on its rows only.
  std::vector<float> y_outside_garbage = y;
  for (std::int64_t e = 0; e < rows * C; ++e)
    if (!in_rows[static_cast<size_t>(e / C)]) y_outside_garbage[e] = 1e6f;
  std::vector<float> bty(x.size(), -7.f);
  P.adjoint_block(b, y_outside_garbage.data(), bty.data(), C);
  for (std::int64_t e = 0; e < cols * C; ++e)
    if (in_cols[static_cast<size_t>(e / C)]) {
      ASSERT_TRUE(same_bits(bty[e], pty[e])) << "adjoint_block, value " << e;
    }

  // The changed rows see only the block's columns: changing every other column leaves them as they were.
  std::vector<float> x_other = x;
  for (std::int64_t e = 0; e < cols * C; ++e)
    if (!in_cols[static_cast<size_t>(e / C)]) x_other[e] += 0.25f;
  std::vector<float> p_other(y.size());
  P.apply_channels(x_other.data(), p_other.data(), C);
  for (std::int64_t e = 0; e < rows * C; ++e)
    if (is_changed[static_cast<size_t>(e / C)]) {
      ASSERT_TRUE(same_bits(p_other[e], px[e])) << "changed row " << e / C << " sees outside the block";
    }
  // Every row that sees a block column is in the block: changing the block's columns changes no other row.
  std::vector<float> x_block = x;
  for (std::int64_t e = 0; e < cols * C; ++e)
    if (in_cols[static_cast<size_t>(e / C)]) x_block[e] += 0.25f;
  std::vector<float> p_block(y.size());
  P.apply_channels(x_block.data(), p_block.data(), C);
  std::int64_t moved = 0;
  for (std::int64_t e = 0; e < rows * C; ++e) {
    if (!in_rows[static_cast<size_t>(e / C)]) {
      ASSERT_TRUE(same_bits(p_block[e], px[e])) << "row " << e / C << " sees the block but is not in it";
    } else {
      moved += p_block[e] != px[e];
    }
  }
  EXPECT_GT(moved, 0);

  // The block's products leave the model's scratch as the full products need it.
  std::vector<float> px2(y.size()), pty2(x.size());
  P.apply_channels(x.data(), px2.data(), C);
  P.adjoint_channels(y.data(), pty2.data(), C);
  EXPECT_EQ(px2, px);
  EXPECT_EQ(pty2, pty);
}

std::vector<IndexRange> a_few_changed_rows(const ForwardModel& P) {
  const std::int64_t R = P.rows_per_view();
  return {{R / 3, R / 3 + 40}, {4 * R + R / 2, 4 * R + R / 2 + 25}, {8 * R + R / 5, 8 * R + R / 5 + 10}};
}

TEST(ProblemBlockTest, FastBlockProductsAreTheFullProductsOnTheBlockAllRows) {
  auto P = make_forward_model(ModelKind::kFast, block_setup(96, 48, 64, 32, false));
  ASSERT_TRUE(P.ok());
  expect_block_facts(**P, a_few_changed_rows(**P), 1);
  expect_block_facts(**P, a_few_changed_rows(**P), 3);
}

TEST(ProblemBlockTest, FastBlockProductsAreTheFullProductsOnTheBlockStepWeights) {
  auto P = make_forward_model(ModelKind::kFast, block_setup(160, 80, 96, 48, true, 5));
  ASSERT_TRUE(P.ok());
  expect_block_facts(**P, a_few_changed_rows(**P), 1);
  expect_block_facts(**P, a_few_changed_rows(**P), 3);
}

TEST(ProblemBlockTest, ABlockOfAnotherModelGoesThroughTheWholeProducts) {
  const ModelSetup a = block_setup(96, 48, 64, 32, false);
  ModelSetup b = a;  // the same sizes, other gazes: other taps and spans
  for (View& v : b.views) v = eye_view(optics::ViewerModel::paper_eye(), {v.gaze.theta_x_deg * 0.5, 0}, v.focus_d, 3);
  auto Pa = make_forward_model(ModelKind::kFast, a), Pb = make_forward_model(ModelKind::kFast, b);
  ASSERT_TRUE(Pa.ok() && Pb.ok());
  auto block = (*Pa)->make_block(a_few_changed_rows(**Pa));
  ASSERT_TRUE(block.ok());
  const std::vector<float> x = random_vector(static_cast<size_t>((*Pb)->cols()), 31), other = random_vector(x.size(), 32);
  std::vector<float> full(static_cast<size_t>((*Pb)->rows())), part(full.size(), -7.f);
  // First a product of something else, so that what the model's scratch holds is not x's.
  (*Pb)->apply(other.data(), full.data());
  (*Pb)->apply_block(**block, x.data(), part.data(), 1);
  (*Pb)->apply(x.data(), full.data());
  for (const IndexRange& r : (*block)->rows)
    for (std::int64_t i = r.begin; i < r.end; ++i) ASSERT_TRUE(same_bits(part[i], full[i])) << "row " << i;
}

TEST(ProblemBlockTest, NoChangedRowsMakeAnEmptyBlock) {
  auto P = make_forward_model(ModelKind::kFast, block_setup(96, 48, 64, 32, false));
  ASSERT_TRUE(P.ok());
  auto b = (*P)->make_block({});
  ASSERT_TRUE(b.ok());
  EXPECT_EQ((*b)->row_count(), 0);
  EXPECT_EQ((*b)->column_count(), 0);
}

TEST(ProblemBlockTest, RefusesRangesOutOfOrderOrOutsideTheRows) {
  auto P = make_forward_model(ModelKind::kFast, block_setup(96, 48, 64, 32, false));
  ASSERT_TRUE(P.ok());
  const std::int64_t n = (*P)->rows();
  for (const std::vector<IndexRange>& bad : std::vector<std::vector<IndexRange>>{{{10, 20}, {5, 8}}, {{n - 2, n + 1}}, {{-1, 3}}, {{9, 4}}}) {
    auto b = (*P)->make_block(bad);
    ASSERT_FALSE(b.ok());
    EXPECT_EQ(b.status().code(), ErrorCode::kInvalidArgument);
    EXPECT_NE(b.status().message().find("changed rows"), std::string::npos) << b.status().message();
  }
}

TEST(ProblemBlockTest, TheExactModelMakesNoBlock) {
  auto P = make_forward_model(ModelKind::kExact, block_setup(48, 24, 32, 16, false, 2));
  ASSERT_TRUE(P.ok());
  auto b = (*P)->make_block({{0, 5}});
  ASSERT_FALSE(b.ok());
  EXPECT_EQ(b.status().code(), ErrorCode::kUnsupported);
}

// "Parallel" prefix: the solver_threads ctest entry (label "threads", the TSan stage) runs Parallel*.
// Up to two threads (the layers) a block's adjoint correlates each layer's rows as their splats end;
// with three and four it splats everything first and then correlates the rows that hold block
// columns (FastBlock::out_items). Every count gives the same bits.
TEST(ParallelProblemBlockTest, TheSameBitsForEveryThreadCount) {
  // 240 x 120 retina, 9 views: a block above the 32768 rows of the parallel paths.
  auto made = make_forward_model(ModelKind::kFast, block_setup(240, 120, 140, 70, false));
  ASSERT_TRUE(made.ok());
  const ForwardModel& P = **made;
  const std::int64_t R = P.rows_per_view();
  std::vector<IndexRange> changed;
  for (int v = 0; v < P.num_views(); ++v) changed.push_back({v * R + R / 2, v * R + R / 2 + 2400});
  auto b = P.make_block(changed);
  ASSERT_TRUE(b.ok());
  ASSERT_GT((*b)->row_count(), 32768);
  const std::vector<float> x = random_vector(static_cast<size_t>(P.cols() * 3), 21), y = random_vector(static_cast<size_t>(P.rows() * 3), 22);
  const std::vector<float> other_x = random_vector(x.size(), 23);
  auto run = [&](int threads, std::vector<float>* px, std::vector<float>* pty) {
    omp_set_num_threads(threads);
    px->assign(y.size(), 0.f);
    pty->assign(x.size(), 0.f);
    // First a product of another x, so that every thread's blurred images hold other values: a
    // row the block's apply forgot to blur would be read stale.
    std::vector<float> scratch(y.size());
    P.apply_channels(other_x.data(), scratch.data(), 3);
    P.apply_block(**b, x.data(), px->data(), 3);
    P.adjoint_block(**b, y.data(), pty->data(), 3);
  };
  std::vector<float> a1, t1;
  run(1, &a1, &t1);
  for (int threads : {2, 3, 4}) {
    std::vector<float> a, t;
    run(threads, &a, &t);
    EXPECT_EQ(a, a1) << threads << " threads";
    EXPECT_EQ(t, t1) << threads << " threads";
  }
  omp_set_num_threads(omp_get_num_procs());
  expect_block_facts(P, changed, 3);
}

}  // namespace
}  // namespace fro::solver
