// The streaming fast-target renderer: every incremental frame equals a full render of it, bit for
// bit, and it re-renders only the tiles a change can reach.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>

#include <omp.h>

#include "solver/baseline/bench_scenes.h"
#include "solver/fast_target_renderer.h"
#include "solver/problem.h"
#include "solver/ray_geometry.h"
#include "solver/targets.h"
#include "test_util.h"

namespace fro::solver {
namespace {

using detail::FastTargetGeometry;
using detail::FastTargetRenderer;
using detail::FastTargetReport;

// 3 gazes x 2 focal depths on a 96x48 retina; `fovea_only` keeps a central disk of pixels (as step
// weights do), else every pixel.
FastTargetGeometry geometry(bool fovea_only) {
  FastTargetGeometry g;
  g.retina = {96, 48, 38.0, 19.0};
  g.default_fov_deg = {38.0, 19.0};
  const optics::ViewerModel eye;
  for (double f : {0.4, 1.0})
    for (double gx : {-10.0, 0.0, 10.0}) g.views.push_back(eye_view(eye, {gx, 0.0}, f, 3));
  if (fovea_only)
    for (int r = 0; r < g.retina.height; ++r)
      for (int c = 0; c < g.retina.width; ++c)
        if (std::hypot(c - 47.5, r - 23.5) < 20) g.pixels.push_back(r * g.retina.width + c);
  g.tile_size = 8;
  return g;
}

std::vector<float> full_render(const Scene& s, const FastTargetGeometry& g, int channels) {
  std::vector<float> out;
  const Status st = detail::render_scene_targets_fast(s, g.default_fov_deg, g.views, g.retina, g.pixels, channels, out);
  EXPECT_TRUE(st.ok()) << st.message();
  return out;
}

// Bit for bit (memcmp), with the first differing row named when they differ.
::testing::AssertionResult same_bits(const std::vector<float>& a, const std::vector<float>& b) {
  if (a.size() != b.size()) return ::testing::AssertionFailure() << "sizes " << a.size() << " and " << b.size();
  if (std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0) return ::testing::AssertionSuccess();
  for (size_t i = 0; i < a.size(); ++i)
    if (std::memcmp(&a[i], &b[i], sizeof(float)) != 0)
      return ::testing::AssertionFailure() << "element " << i << ": " << a[i] << " against " << b[i];
  return ::testing::AssertionFailure();
}

// What FastTargetRenderer::interleaved_targets() must hold: the planar targets, [r * C + c]; or
// nothing (a null pointer) for one channel.
::testing::AssertionResult interleaves(const FastTargetRenderer& r, const std::vector<float>& planar, int channels) {
  const float* got = r.interleaved_targets();
  if (channels == 1) {
    if (got) return ::testing::AssertionFailure() << "one channel, but interleaved targets are kept";
    return ::testing::AssertionSuccess();
  }
  if (!got) return ::testing::AssertionFailure() << "no interleaved targets for " << channels << " channels";
  const size_t rows = planar.size() / static_cast<size_t>(channels);
  std::vector<float> want(planar.size());
  for (size_t i = 0; i < rows; ++i)
    for (int c = 0; c < channels; ++c) want[i * channels + c] = planar[c * rows + i];
  return same_bits(std::vector<float>(got, got + planar.size()), want);
}

std::unique_ptr<FastTargetRenderer> make_renderer(const FastTargetGeometry& g) {
  auto r = FastTargetRenderer::create(g);
  EXPECT_TRUE(r.ok()) << r.status().message();
  return r.ok() ? std::move(*r) : nullptr;
}

baseline::SceneGeometry small_scene_geometry(bool grey) {
  baseline::SceneGeometry sg;
  sg.width = 96;
  sg.height = 48;
  sg.grey = grey;
  return sg;
}

TEST(FastTargetRenderer, EveryFrameOfAMovingObjectEqualsAFullRender) {
  for (bool fovea_only : {false, true}) {
    for (bool grey : {false, true}) {
      const FastTargetGeometry g = geometry(fovea_only);
      auto frames = baseline::moving_object_sequence(small_scene_geometry(grey), 1.0, 0.4, 0.10, 1.0, 5);
      ASSERT_TRUE(frames.ok()) << frames.status().message();
      auto r = make_renderer(g);
      ASSERT_TRUE(r);
      const int channels = grey ? 1 : 3;
      std::vector<float> before;
      for (size_t f = 0; f < frames->size(); ++f) {
        auto rep = r->render((*frames)[f], channels);
        ASSERT_TRUE(rep.ok()) << rep.status().message();
        EXPECT_EQ(rep->full, f == 0);
        const std::vector<float> full = full_render((*frames)[f], g, channels);
        EXPECT_TRUE(same_bits(r->targets(), full)) << "frame " << f << ", fovea_only " << fovea_only << ", grey " << grey;
        EXPECT_TRUE(interleaves(*r, full, channels)) << "frame " << f << ", fovea_only " << fovea_only << ", grey " << grey;
        // The changed rows are exactly those whose bits differ from the previous frame's in some
        // channel, and fewer than the re-rendered ones (whole tiles).
        const std::int64_t rows = r->rows();
        std::vector<char> differs(static_cast<size_t>(rows), 0), listed(static_cast<size_t>(rows), 0);
        std::int64_t n_differ = 0;
        if (f > 0)
          for (std::int64_t row = 0; row < rows; ++row) {
            for (int c = 0; c < channels; ++c)
              differs[static_cast<size_t>(row)] |= std::memcmp(&full[static_cast<size_t>(c * rows + row)], &before[static_cast<size_t>(c * rows + row)], sizeof(float)) != 0;
            n_differ += differs[static_cast<size_t>(row)];
          }
        std::int64_t last = -1;
        for (const IndexRange& run : r->changed_rows()) {
          ASSERT_GT(run.begin, last) << "changed rows out of order or touching";
          last = run.end;
          std::fill(listed.begin() + run.begin, listed.begin() + run.end, 1);
        }
        EXPECT_EQ(listed, differs) << "frame " << f << ", fovea_only " << fovea_only << ", grey " << grey;
        if (f > 0) {
          EXPECT_GT(n_differ, 0);
          EXPECT_LT(n_differ, rep->rows_rendered);
        }
        before = full;
        if (f > 0) {
          // The object moves: some tiles change, but the static background elsewhere is kept.
          EXPECT_GT(rep->tiles_rendered, 0) << f;
          EXPECT_LT(rep->tiles_rendered, rep->tiles_total) << f;
          EXPECT_EQ(rep->planes_changed, 1) << f;  // the background did not change
        }
      }
    }
  }
}

// Views with per-layer pupil samples (adaptive plans; View::layer_samples of a two-layer stack):
// a scene plane is a layer of its own, so its targets take the view's finest sampling, as a view
// without per-layer samples at that count gives (this failed: "layer_samples has 2 entries for 1
// layers").
TEST(FastTargetRenderer, ViewsWithPerLayerSamplesRenderWithTheirFinestSampling) {
  FastTargetGeometry per_layer = geometry(true), finest = geometry(true);
  const optics::ViewerModel eye;
  const FastTargetGeometry plain = geometry(true);
  for (size_t v = 0; v < per_layer.views.size(); ++v) {
    const View& base = plain.views[v];
    per_layer.views[v] = eye_view(eye, base.gaze, base.focus_d, std::vector<int>{2, 5});
    finest.views[v] = eye_view(eye, base.gaze, base.focus_d, 5);
    ASSERT_EQ(per_layer.views[v].layer_samples.size(), 2u);
  }
  auto frames = baseline::moving_object_sequence(small_scene_geometry(false), 1.0, 0.4, 0.10, 1.0, 2);
  ASSERT_TRUE(frames.ok()) << frames.status().message();
  EXPECT_TRUE(same_bits(full_render(frames->front(), per_layer, 3), full_render(frames->front(), finest, 3)));
  auto r = make_renderer(per_layer);
  ASSERT_TRUE(r);
  for (const Scene& frame : *frames) {
    auto rep = r->render(frame, 3);
    ASSERT_TRUE(rep.ok()) << rep.status().message();
    EXPECT_TRUE(same_bits(r->targets(), full_render(frame, finest, 3)));
  }
}

TEST(FastTargetRenderer, AnIdenticalFrameRendersNothing) {
  const FastTargetGeometry g = geometry(false);
  auto frames = baseline::moving_object_sequence(small_scene_geometry(false), 1.0, 0.4, 0.10, 1.0, 1);
  ASSERT_TRUE(frames.ok());
  auto r = make_renderer(g);
  ASSERT_TRUE(r);
  ASSERT_TRUE(r->render(frames->front(), 3).ok());
  const std::vector<float> first = r->targets();
  Scene copy = frames->front();
  for (auto& p : copy.planes) p.color = p.color.clone(), p.alpha = p.alpha.empty() ? cv::Mat() : p.alpha.clone();  // equal, not shared
  auto rep = r->render(copy, 3);
  ASSERT_TRUE(rep.ok());
  EXPECT_FALSE(rep->full);
  EXPECT_EQ(rep->tiles_rendered, 0);
  EXPECT_EQ(rep->rows_rendered, 0);
  EXPECT_EQ(rep->planes_changed, 0);
  EXPECT_GT(rep->tiles_total, 0);
  EXPECT_TRUE(same_bits(r->targets(), first));
}

TEST(FastTargetRenderer, AChangeInOneCornerRerendersOnlyTheTilesNearIt) {
  const FastTargetGeometry g = geometry(false);
  Scene a = testing::plane_scene(1.0, 96, 48, 1);
  Scene b = a;
  b.planes[0].color = a.planes[0].color.clone();
  b.planes[0].color(cv::Rect(0, 0, 3, 3)).setTo(0.99);  // the top-left corner of the plane
  auto r = make_renderer(g);
  ASSERT_TRUE(r);
  ASSERT_TRUE(r->render(a, 1).ok());
  auto rep = r->render(b, 1);
  ASSERT_TRUE(rep.ok());
  EXPECT_TRUE(same_bits(r->targets(), full_render(b, g, 1)));
  EXPECT_GT(rep->tiles_rendered, 0);
  // A 3x3 patch blurred by at most a few pixels reaches one or two 8x8 tiles per view.
  EXPECT_LE(rep->tiles_rendered, 4 * static_cast<std::int64_t>(g.views.size())) << rep->tiles_rendered << " of " << rep->tiles_total;
  // And it was needed: the corner's targets did change.
  EXPECT_FALSE(same_bits(r->targets(), full_render(a, g, 1)));
}

TEST(FastTargetRenderer, PlanesThatVanishAndAppearAgain) {
  const FastTargetGeometry g = geometry(true);
  auto frames = baseline::moving_object_sequence(small_scene_geometry(false), 1.0, 0.4, 0.10, 1.0, 1);
  ASSERT_TRUE(frames.ok());
  const Scene with_object = frames->front();
  Scene without = with_object;
  without.planes[0].alpha = cv::Mat(with_object.planes[0].alpha.size(), CV_32FC1, cv::Scalar(0));  // the object vanishes
  Scene moved = with_object;
  moved.planes[0].alpha = cv::Mat(with_object.planes[0].alpha.size(), CV_32FC1, cv::Scalar(0));
  moved.planes[0].alpha(cv::Rect(60, 10, 20, 20)).setTo(1);  // and appears elsewhere
  auto r = make_renderer(g);
  ASSERT_TRUE(r);
  for (const Scene* s : std::vector<const Scene*>{&without, &with_object, &without, &moved, &with_object}) {
    auto rep = r->render(*s, 3);
    ASSERT_TRUE(rep.ok()) << rep.status().message();
    EXPECT_TRUE(same_bits(r->targets(), full_render(*s, g, 3))) << (s == &without ? "without" : s == &moved ? "moved" : "with");
  }
  // Two empty frames in a row: nothing to do.
  ASSERT_TRUE(r->render(without, 3).ok());
  auto rep = r->render(without, 3);
  ASSERT_TRUE(rep.ok());
  EXPECT_EQ(rep->tiles_rendered, 0);
}

TEST(FastTargetRenderer, AStructureOrChannelChangeRendersEverything) {
  const FastTargetGeometry g = geometry(false);
  auto r = make_renderer(g);
  ASSERT_TRUE(r);
  const Scene a = testing::plane_scene(1.0, 96, 48, 3);
  ASSERT_TRUE(r->render(a, 3).ok());
  Scene deeper = a;
  deeper.planes[0].depth_d = 0.7;
  auto rep = r->render(deeper, 3);
  ASSERT_TRUE(rep.ok());
  EXPECT_TRUE(rep->full);
  EXPECT_NE(rep->full_reason.find("depth"), std::string::npos) << rep->full_reason;
  EXPECT_EQ(rep->tiles_rendered, rep->tiles_total);
  EXPECT_TRUE(same_bits(r->targets(), full_render(deeper, g, 3)));
  rep = r->render(deeper, 1);
  ASSERT_TRUE(rep.ok());
  EXPECT_TRUE(rep->full);
  EXPECT_NE(rep->full_reason.find("channel"), std::string::npos) << rep->full_reason;
  EXPECT_TRUE(same_bits(r->targets(), full_render(deeper, g, 1)));
  EXPECT_TRUE(interleaves(*r, r->targets(), 1));  // the three channels' are gone
  Scene two = deeper;
  two.planes.push_back(deeper.planes[0]);
  two.planes[1].depth_d = 0.2;
  rep = r->render(two, 1);
  ASSERT_TRUE(rep.ok());
  EXPECT_TRUE(rep->full);
  EXPECT_NE(rep->full_reason.find("plane count"), std::string::npos) << rep->full_reason;
}

TEST(FastTargetRenderer, RefusesBadInputAndKeepsItsFrame) {
  FastTargetGeometry g = geometry(false);
  FastTargetGeometry no_views = g;
  no_views.views.clear();
  auto bad = FastTargetRenderer::create(no_views);
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.status().code(), ErrorCode::kInvalidArgument);
  EXPECT_NE(bad.status().message().find("views"), std::string::npos) << bad.status().message();
  FastTargetGeometry unsorted = geometry(true);
  std::swap(unsorted.pixels[0], unsorted.pixels[1]);
  bad = FastTargetRenderer::create(unsorted);
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("ascending"), std::string::npos) << bad.status().message();
  FastTargetGeometry outside = geometry(true);
  outside.pixels.back() = g.retina.width * g.retina.height;
  bad = FastTargetRenderer::create(outside);
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("outside"), std::string::npos) << bad.status().message();
  FastTargetGeometry tiny_tiles = g;
  tiny_tiles.tile_size = 0;
  EXPECT_FALSE(FastTargetRenderer::create(tiny_tiles).ok());
  FastTargetGeometry no_rows_per_model = g;
  no_rows_per_model.min_rows_per_model = 0;
  bad = FastTargetRenderer::create(no_rows_per_model);
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("min_rows_per_model"), std::string::npos) << bad.status().message();

  auto r = make_renderer(g);
  ASSERT_TRUE(r);
  const Scene a = testing::plane_scene(1.0, 96, 48, 1);
  ASSERT_TRUE(r->render(a, 1).ok());
  const std::vector<float> kept = r->targets();
  auto two_channels = r->render(a, 2);
  ASSERT_FALSE(two_channels.ok());
  EXPECT_NE(two_channels.status().message().find("channels"), std::string::npos) << two_channels.status().message();
  Scene nan_depth = a;
  nan_depth.planes[0].depth_d = std::nan("");
  EXPECT_FALSE(r->render(nan_depth, 1).ok());
  EXPECT_FALSE(r->render(Scene{}, 1).ok());
  // Bad pixels in a frame of the same structure (the incremental path's own range check).
  for (float bad_value : {std::nanf(""), 1.5f, -0.5f}) {
    Scene bad_pixel = a;
    bad_pixel.planes[0].color = a.planes[0].color.clone();
    bad_pixel.planes[0].color.at<float>(20, 47) = bad_value;
    auto refused = r->render(bad_pixel, 1);
    ASSERT_FALSE(refused.ok()) << bad_value;
    EXPECT_EQ(refused.status().code(), ErrorCode::kInvalidArgument) << bad_value;
    EXPECT_NE(refused.status().message().find("planes[0]"), std::string::npos) << refused.status().message();
  }
  EXPECT_TRUE(same_bits(r->targets(), kept));  // refused frames change nothing
  auto rep = r->render(a, 1);
  ASSERT_TRUE(rep.ok());
  EXPECT_FALSE(rep->full);  // the last good frame is still the base
  EXPECT_EQ(rep->tiles_rendered, 0);
}

TEST(FastTargetRenderer, HistoryBytesCountTheInterleavedCopyAndThePremultipliedChannels) {
  FastTargetGeometry g = geometry(false);
  auto frames = baseline::moving_object_sequence(small_scene_geometry(false), 1.0, 0.4, 0.10, 1.0, 2);
  ASSERT_TRUE(frames.ok());
  auto r = make_renderer(g);
  ASSERT_TRUE(r);
  const Scene& s = frames->front();
  const std::uint64_t rows = static_cast<std::uint64_t>(r->rows()), planes = s.planes.size();
  ASSERT_GT(rows, 0u);
  std::uint64_t pixels = 0;
  for (const ScenePlane& p : s.planes) pixels += p.color.total();
  // Per plane, two more seen channels (4 bytes a row each) and two more premultiplied channels (4
  // bytes a pixel each); once, the interleaved copy (12 bytes a row).
  EXPECT_EQ(r->history_bytes(s, 3) - r->history_bytes(s, 1), planes * rows * 8 + pixels * 8 + rows * 12);
}

TEST(FastTargetRenderer, AFrameTooLargeToKeepRendersInFullEveryTime) {
  FastTargetGeometry g = geometry(false);
  g.max_history_bytes = 1024;
  auto frames = baseline::moving_object_sequence(small_scene_geometry(false), 1.0, 0.4, 0.10, 1.0, 3);
  ASSERT_TRUE(frames.ok());
  auto r = make_renderer(g);
  ASSERT_TRUE(r);
  for (const Scene& s : *frames) {
    auto rep = r->render(s, 3);
    ASSERT_TRUE(rep.ok()) << rep.status().message();
    EXPECT_TRUE(rep->full);
    EXPECT_NE(rep->full_reason.find("max_history_bytes"), std::string::npos) << rep->full_reason;
    EXPECT_TRUE(same_bits(r->targets(), full_render(s, g, 3)));
    EXPECT_EQ(r->interleaved_targets(), nullptr);  // no frame is kept: the solver transposes it
  }
}

// The "Parallel" prefix puts it in the threads-labelled ctest entry (tests/solver/CMakeLists.txt):
// the pieces of the families' rows go to models side by side and the compositing splits its runs
// over the threads. With the default pieces and with pieces of a few rows (many models per family).
TEST(ParallelStreamingTargets, OneAndTwoThreadsGiveTheSameBits) {
  auto frames = baseline::moving_object_sequence(small_scene_geometry(false), 1.0, 0.4, 0.10, 1.0, 4);
  ASSERT_TRUE(frames.ok());
  for (std::int64_t min_rows : {FastTargetGeometry{}.min_rows_per_model, std::int64_t{16}}) {
    FastTargetGeometry g = geometry(true);
    g.min_rows_per_model = min_rows;
    std::vector<std::vector<float>> by_threads[2];
    for (int threads : {1, 2}) {
      omp_set_num_threads(threads);
      auto r = make_renderer(g);
      ASSERT_TRUE(r);
      for (const Scene& s : *frames) {
        ASSERT_TRUE(r->render(s, 3).ok());
        by_threads[threads - 1].push_back(r->targets());
      }
    }
    omp_set_num_threads(omp_get_num_procs());
    for (size_t f = 0; f < frames->size(); ++f) {
      EXPECT_TRUE(same_bits(by_threads[0][f], by_threads[1][f])) << "frame " << f << ", min_rows_per_model " << min_rows;
      EXPECT_TRUE(same_bits(by_threads[1][f], full_render((*frames)[f], g, 3))) << "frame " << f << ", min_rows_per_model " << min_rows;
    }
  }
}

TEST(FastTargetRenderer, ReportsAsJson) {
  FastTargetReport rep;
  rep.full = false;
  rep.tiles_total = 10;
  rep.tiles_rendered = 3;
  const auto j = rep.to_json();
  EXPECT_DOUBLE_EQ(j.at("tile_fraction").get<double>(), 0.3);
  EXPECT_FALSE(j.at("full").get<bool>());
}

}  // namespace
}  // namespace fro::solver
