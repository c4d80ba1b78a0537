// The streaming pipeline's contract: bounded queues, drops counted when the solver falls behind,
// the last good frame kept, warm starts, per-frame figures, and a device fault stopping the stream.
#include <atomic>
#include <mutex>
#include <thread>

#include <gtest/gtest.h>

#include "daemon/stream_pipeline.h"

namespace fro::daemon {
namespace {

using namespace std::chrono_literals;

struct Recorder {
  std::mutex mutex;
  std::vector<uint64_t> presented;
  std::vector<FrameReport> reports;
  std::atomic<int> warm_starts{0};
  std::atomic<int> solves{0};
};

StreamStages stages(Recorder& rec, std::chrono::milliseconds solve_time, std::function<Status(uint64_t)> solve_fails = {}) {
  StreamStages s;
  s.source = [](StreamFrame& f) {
    f.scene = static_cast<int>(f.index);
    return Status::Ok();
  };
  s.targets = [](StreamFrame& f) {
    f.targets = std::any_cast<int>(f.scene) * 2;
    return Status::Ok();
  };
  s.solve = [&rec, solve_time, solve_fails](StreamFrame& f, const StreamFrame* previous) {
    ++rec.solves;
    if (previous) ++rec.warm_starts;
    std::this_thread::sleep_for(solve_time);
    if (solve_fails) FRO_RETURN_IF_ERROR(solve_fails(f.index));
    f.layers = {cv::Mat(2, 2, CV_32FC1, cv::Scalar(static_cast<float>(std::any_cast<int>(f.targets))))};
    f.residual = 0.01 * static_cast<double>(f.index + 1);
    f.iterations = 5;
    return Status::Ok();
  };
  s.align = [](StreamFrame& f) {
    f.encoded = {cv::Mat(2, 2, CV_8UC3, cv::Scalar::all(1))};
    return Status::Ok();
  };
  s.present = [&rec](const StreamFrame& f) {
    std::lock_guard lock(rec.mutex);
    rec.presented.push_back(f.index);
    return Status::Ok();
  };
  return s;
}

TEST(StreamPipeline, KeepsUpWhenEveryStageIsFast) {
  Recorder rec;
  StreamOptions o;
  o.source_fps = 50;
  o.display_fps = 100;
  o.max_frames = 20;
  auto p = StreamPipeline::start(stages(rec, 1ms), o, [&](const FrameReport& r) {
    std::lock_guard lock(rec.mutex);
    rec.reports.push_back(r);
  });
  ASSERT_TRUE(p.ok()) << p.status().to_string();
  ASSERT_TRUE((*p)->wait(5s));
  StreamStats s = (*p)->stats();
  EXPECT_EQ(s.produced, 20u);
  EXPECT_EQ(s.presented + s.dropped(), 20u);
  EXPECT_GE(s.presented, 10u);  // a loaded machine may drop some; what matters is the count adds up
  EXPECT_EQ(s.failed, 0u);
  EXPECT_LE(s.max_queue_fill, o.queue_depth);
  // Frames arrive in order, with their figures.
  std::lock_guard lock(rec.mutex);
  for (size_t i = 1; i < rec.presented.size(); ++i) EXPECT_GT(rec.presented[i], rec.presented[i - 1]);
  ASSERT_FALSE(rec.reports.empty());
  EXPECT_GT(rec.reports.back().latency_ms, 0);
  EXPECT_GT(rec.reports.back().residual, 0);
  EXPECT_EQ(rec.reports.back().iterations, 5);
  EXPECT_GT(rec.warm_starts.load(), 0);  // every solve after the first starts from the previous layers
  EXPECT_EQ(rec.warm_starts.load(), rec.solves.load() - 1);
}

TEST(StreamPipeline, SolverFallingBehindDropsFramesAndKeepsTheLastGood) {
  Recorder rec;
  StreamOptions o;
  o.source_fps = 100;  // 10 ms per frame
  o.display_fps = 100;
  o.queue_depth = 2;
  o.duration_s = 0.6;
  // The solver takes 50 ms: it can keep up with one frame in five.
  auto p = StreamPipeline::start(stages(rec, 50ms), o);
  ASSERT_TRUE(p.ok());
  ASSERT_TRUE((*p)->wait(5s));
  StreamStats s = (*p)->stats();
  EXPECT_GT(s.dropped(), s.produced / 2) << s.to_json().dump();
  EXPECT_GT(s.stale_slots, 0u);  // slots with no new frame kept the last good one
  EXPECT_LE(s.max_queue_fill, o.queue_depth);  // nothing queued without bound
  EXPECT_GE(s.presented, 3u);
  EXPECT_LE(s.presented, s.produced / 3);
  // The count adds up: every produced frame was presented, dropped or still in flight at the end.
  EXPECT_LE(s.presented + s.dropped() + s.failed, s.produced);
}

TEST(StreamPipeline, FailedSolveLeavesTheLastGoodFrameShowing) {
  Recorder rec;
  StreamOptions o;
  o.source_fps = 40;
  o.display_fps = 40;
  o.max_frames = 12;
  auto p = StreamPipeline::start(stages(rec, 1ms, [](uint64_t i) { return i >= 4 && i < 8 ? InvalidArgument("bad frame") : Status::Ok(); }), o);
  ASSERT_TRUE(p.ok());
  ASSERT_TRUE((*p)->wait(5s));
  StreamStats s = (*p)->stats();
  EXPECT_EQ(s.failed, 4u);
  EXPECT_NE(s.last_error.find("bad frame"), std::string::npos);
  EXPECT_GT(s.stale_slots, 0u);
  std::lock_guard lock(rec.mutex);
  for (uint64_t i : rec.presented) EXPECT_TRUE(i < 4 || i >= 8) << i;
}

TEST(StreamPipeline, DeviceFaultStopsTheStreamAndIsReported) {
  Recorder rec;
  StreamOptions o;
  o.source_fps = 50;
  o.display_fps = 50;
  StreamStages s = stages(rec, 1ms);
  std::atomic<int> shown{0};
  s.present = [&](const StreamFrame&) { return ++shown > 5 ? Disconnected("panel sim:1 went away") : Status::Ok(); };
  std::atomic<int> faults{0};
  auto p = StreamPipeline::start(std::move(s), o, {}, [&](const Status& st) {
    EXPECT_EQ(st.code(), ErrorCode::kDisconnected);
    ++faults;
  });
  ASSERT_TRUE(p.ok());
  ASSERT_TRUE((*p)->wait(5s));
  EXPECT_EQ(faults.load(), 1);
  EXPECT_EQ((*p)->stats().presented, 5u);
}

TEST(StreamPipeline, StopEndsItPromptly) {
  Recorder rec;
  StreamOptions o;
  o.source_fps = 20;
  o.display_fps = 20;
  auto p = StreamPipeline::start(stages(rec, 1ms), o);
  ASSERT_TRUE(p.ok());
  std::this_thread::sleep_for(100ms);
  const auto t = std::chrono::steady_clock::now();
  (*p)->stop();
  EXPECT_TRUE((*p)->wait(2s));
  p->reset();
  EXPECT_LT(std::chrono::steady_clock::now() - t, 1s);
}

TEST(StreamPipeline, RefusesBadOptionsAndMissingStages) {
  Recorder rec;
  StreamOptions bad;
  bad.source_fps = 0;
  EXPECT_FALSE(StreamPipeline::start(stages(rec, 1ms), bad).ok());
  bad = {};
  bad.queue_depth = 0;
  EXPECT_FALSE(StreamPipeline::start(stages(rec, 1ms), bad).ok());
  StreamStages missing = stages(rec, 1ms);
  missing.align = nullptr;
  EXPECT_FALSE(StreamPipeline::start(std::move(missing), {}).ok());
}

}  // namespace
}  // namespace fro::daemon
