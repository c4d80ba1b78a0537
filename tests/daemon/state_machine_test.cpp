#include <gtest/gtest.h>

#include "daemon/job_runner.h"
#include "daemon/state_machine.h"

#include <thread>

namespace fro::daemon {
namespace {

using namespace std::chrono_literals;

TEST(StateMachine, BusyStatesAreEnteredFromIdleOnly) {
  StateMachine m;
  std::vector<std::string> moves;
  m.set_listener([&](State from, State to, const std::string&) { moves.push_back(std::string(state_name(from)) + ">" + std::string(state_name(to))); });
  ASSERT_TRUE(m.begin(State::kStreaming, "stream still", "stream_start").ok());
  Status refused = m.begin(State::kCalibrating, "calibrate_axis", "calibrate_axis");
  ASSERT_FALSE(refused.ok());
  EXPECT_EQ(refused.code(), ErrorCode::kFailedPrecondition);
  // The reason names the command, the state and the way out.
  EXPECT_NE(refused.message().find("calibrate_axis"), std::string::npos);
  EXPECT_NE(refused.message().find("streaming"), std::string::npos);
  EXPECT_NE(refused.message().find("stream_stop"), std::string::npos);
  m.end(State::kStreaming);
  EXPECT_EQ(m.state(), State::kIdle);
  EXPECT_EQ(moves, (std::vector<std::string>{"idle>streaming", "streaming>idle"}));
}

TEST(StateMachine, FaultOutlivesTheEndOfTheWorkItInterrupted) {
  StateMachine m;
  ASSERT_TRUE(m.begin(State::kCalibrating, "calibrate_axis", "calibrate_axis").ok());
  m.fault("disconnected: camera sim: went away");
  m.end(State::kCalibrating);  // the job ends afterwards: the fault stays
  EXPECT_EQ(m.state(), State::kFault);
  EXPECT_NE(m.detail().find("camera"), std::string::npos);
  Status refused = m.check("solve", {State::kIdle});
  EXPECT_NE(refused.message().find("fault"), std::string::npos);
  m.recovered();
  EXPECT_EQ(m.state(), State::kIdle);
  EXPECT_TRUE(m.check("solve", {State::kIdle}).ok());
}

TEST(JobRunner, ReportsProgressAndHonoursCancel) {
  std::atomic<int> progress{0};
  std::atomic<bool> done{false};
  Status final_status;
  JobRunner jobs([&](uint64_t, const std::string&, double, const std::string&) { ++progress; },
                 [&](uint64_t, const std::string&, const Result<nlohmann::json>& r, double) {
                   final_status = r.status();
                   done = true;
                 });
  auto id = jobs.start("long", [](JobContext& job) -> Result<nlohmann::json> {
    for (int i = 0; i < 1000; ++i) {
      if (job.cancelled()) return job.cancelled_status("long");
      job.progress(i / 1000.0, "step");
      std::this_thread::sleep_for(1ms);
    }
    return nlohmann::json{{"finished", true}};
  });
  ASSERT_TRUE(id.ok());
  EXPECT_FALSE(jobs.start("second", [](JobContext&) -> Result<nlohmann::json> { return nlohmann::json{}; }).ok());
  std::this_thread::sleep_for(30ms);
  EXPECT_FALSE(jobs.cancel(*id + 7).ok());
  ASSERT_TRUE(jobs.cancel(*id).ok());
  for (int i = 0; i < 200 && !done; ++i) std::this_thread::sleep_for(5ms);
  ASSERT_TRUE(done);
  EXPECT_EQ(final_status.code(), ErrorCode::kCancelled);
  EXPECT_GT(progress.load(), 0);
  EXPECT_FALSE(jobs.running());
  EXPECT_FALSE(jobs.cancel().ok());
}

TEST(JobRunner, ExceptionsInWorkBecomeInternalErrors) {
  std::atomic<bool> done{false};
  Status st;
  JobRunner jobs({}, [&](uint64_t, const std::string&, const Result<nlohmann::json>& r, double) {
    st = r.status();
    done = true;
  });
  ASSERT_TRUE(jobs.start("throws", [](JobContext&) -> Result<nlohmann::json> { throw std::runtime_error("cv::Exception"); }).ok());
  for (int i = 0; i < 200 && !done; ++i) std::this_thread::sleep_for(5ms);
  EXPECT_EQ(st.code(), ErrorCode::kInternal);
  EXPECT_NE(st.message().find("cv::Exception"), std::string::npos);
}

}  // namespace
}  // namespace fro::daemon
