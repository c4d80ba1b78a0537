// The controller's state handling with a workbench whose timing and faults the test controls:
// refusals by state, progress and cancel, DONE to the client that asked, the fault state and the
// recovery when the device returns.
#include <atomic>
#include <mutex>
#include <thread>

#include <gtest/gtest.h>

#include "daemon/controller.h"

namespace fro::daemon {
namespace {

using namespace std::chrono_literals;

class ScriptedBench : public Workbench {
 public:
  std::atomic<bool> device_present{true};
  std::atomic<int> calibration_steps{50};
  std::atomic<int> reconnects{0};

  nlohmann::json describe() const override { return {{"rig_id", "scripted"}}; }
  Status check_devices() override { return device_present ? Status::Ok() : Disconnected("camera test: gone"); }
  Status reconnect() override {
    ++reconnects;
    return device_present ? Status::Ok() : Disconnected("camera test: still gone");
  }
  Result<nlohmann::json> load_scene(const LoadSceneRequest& r) override { return nlohmann::json{{"path", r.path}}; }
  Result<nlohmann::json> solve(const SolveRequest& r, JobContext& job) override {
    job.progress(0.5, "half");
    return nlohmann::json{{"method", r.method}};
  }
  Result<nlohmann::json> show(const ShowRequest&) override { return nlohmann::json::object(); }
  Result<nlohmann::json> calibrate_axis(const CalibrateAxisRequest&, JobContext& job) override {
    for (int i = 0; i < calibration_steps; ++i) {
      if (job.cancelled()) return job.cancelled_status("calibrate_axis");
      if (!device_present) return Disconnected("camera test: went away mid-calibration");
      job.progress(static_cast<double>(i) / calibration_steps, "angle " + std::to_string(i));
      std::this_thread::sleep_for(5ms);
    }
    return nlohmann::json{{"axis_mm", 35.0}};
  }
  Status axis_key(const AxisKeyRequest&) override { return FailedPrecondition("not interactive"); }
  Result<nlohmann::json> calibrate_color(const CalibrateColorRequest&, JobContext&) override { return nlohmann::json::object(); }
  Result<nlohmann::json> sweep(const SweepRequest&, JobContext&) override { return nlohmann::json::object(); }
  Result<nlohmann::json> stage_status() override { return nlohmann::json{{"position_deg", 0.0}}; }
  Result<nlohmann::json> stage_motion(const StageRequest&, JobContext&) override { return nlohmann::json::object(); }
  Result<StreamSetup> stream(const StreamStartRequest&) override {
    StreamSetup s;
    s.options.source_fps = 50;
    s.options.display_fps = 50;
    s.stages.source = [](StreamFrame&) { return Status::Ok(); };
    s.stages.targets = [](StreamFrame&) { return Status::Ok(); };
    s.stages.solve = [](StreamFrame& f, const StreamFrame*) {
      f.residual = 0.1;
      return Status::Ok();
    };
    s.stages.align = [](StreamFrame&) { return Status::Ok(); };
    s.stages.present = [this](const StreamFrame&) { return device_present ? Status::Ok() : Disconnected("panel test: gone"); };
    return s;
  }
};

struct Events {
  std::mutex mutex;
  std::vector<std::pair<std::optional<ClientId>, nlohmann::json>> list;
  std::vector<nlohmann::json> of(const std::string& cls) {
    std::lock_guard lock(mutex);
    std::vector<nlohmann::json> out;
    for (auto& [c, e] : list)
      if (e["class"] == cls) out.push_back(e);
    return out;
  }
  bool wait_for(const std::string& cls, std::chrono::milliseconds timeout) {
    const auto end = std::chrono::steady_clock::now() + timeout;
    while (std::chrono::steady_clock::now() < end) {
      if (!of(cls).empty()) return true;
      std::this_thread::sleep_for(5ms);
    }
    return false;
  }
};

class ControllerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    auto b = std::make_unique<ScriptedBench>();
    bench_ = b.get();
    ControllerOptions o;
    o.monitor_period = 10ms;
    o.health_period = 20ms;
    o.progress_min_interval_s = 0;
    controller_ = std::make_unique<Controller>(std::move(b), [this](const std::string&, nlohmann::json e, std::optional<ClientId> c) {
      std::lock_guard lock(events_.mutex);
      events_.list.emplace_back(c, std::move(e));
    }, o);
  }
  nlohmann::json call(const nlohmann::json& body) {
    Request r;
    r.cmd = body["cmd"];
    r.body = body;
    return controller_->handle(session_, r);
  }
  bool wait_state(State s, std::chrono::milliseconds timeout = 3s) {
    const auto end = std::chrono::steady_clock::now() + timeout;
    while (std::chrono::steady_clock::now() < end) {
      if (controller_->state() == s) return true;
      std::this_thread::sleep_for(5ms);
    }
    return false;
  }
  ScriptedBench* bench_ = nullptr;
  Events events_;
  Session session_{7, false, true, {}};
  std::unique_ptr<Controller> controller_;
};

TEST_F(ControllerTest, LongWorkIsAcceptedThenReportsProgressAndDoneToItsClient) {
  auto r = call({{"cmd", "calibrate_axis"}});
  ASSERT_EQ(r["class"], "ACCEPTED") << r.dump();
  EXPECT_EQ(controller_->state(), State::kCalibrating);
  // While it runs, other work is refused with the reason; status still answers.
  auto refused = call({{"cmd", "solve"}});
  EXPECT_EQ(refused["class"], "ERROR");
  EXPECT_EQ(refused["code"], "failed_precondition");
  EXPECT_NE(refused["message"].get<std::string>().find("calibrating"), std::string::npos);
  EXPECT_EQ(call({{"cmd", "status"}})["state"], "calibrating");
  ASSERT_TRUE(events_.wait_for("DONE", 5s));
  EXPECT_TRUE(wait_state(State::kIdle));
  auto done = events_.of("DONE").front();
  EXPECT_TRUE(done["ok"].get<bool>());
  EXPECT_EQ(done["result"]["axis_mm"], 35.0);
  EXPECT_FALSE(events_.of("PROGRESS").empty());
  std::lock_guard lock(events_.mutex);
  for (auto& [client, e] : events_.list) {
    if (e["class"] == "DONE" || e["class"] == "PROGRESS") {
      EXPECT_EQ(client, std::optional<ClientId>(7));
    }
  }
}

TEST_F(ControllerTest, CancelStopsTheJobAndReturnsToIdle) {
  bench_->calibration_steps = 100000;
  ASSERT_EQ(call({{"cmd", "calibrate_axis"}})["class"], "ACCEPTED");
  std::this_thread::sleep_for(30ms);
  EXPECT_EQ(call({{"cmd", "cancel"}})["class"], "CANCEL");
  ASSERT_TRUE(events_.wait_for("DONE", 3s));
  auto done = events_.of("DONE").front();
  EXPECT_FALSE(done["ok"].get<bool>());
  EXPECT_EQ(done["error"]["code"], "cancelled");
  EXPECT_TRUE(wait_state(State::kIdle));
}

TEST_F(ControllerTest, StreamingRefusesCalibrationAndStopsOnRequest) {
  auto r = call({{"cmd", "stream_start"}});
  ASSERT_EQ(r["class"], "STREAM") << r.dump();
  EXPECT_EQ(controller_->state(), State::kStreaming);
  auto refused = call({{"cmd", "calibrate_color"}});
  EXPECT_EQ(refused["class"], "ERROR");
  EXPECT_NE(refused["message"].get<std::string>().find("stream_stop"), std::string::npos);
  std::this_thread::sleep_for(150ms);
  auto stopped = call({{"cmd", "stream_stop"}});
  ASSERT_EQ(stopped["class"], "STREAM");
  EXPECT_GT(stopped["stats"]["presented"].get<int>(), 0);
  EXPECT_EQ(controller_->state(), State::kIdle);
  EXPECT_FALSE(events_.of("FRAME").empty());
  EXPECT_EQ(call({{"cmd", "stream_stop"}})["class"], "ERROR");
}

TEST_F(ControllerTest, DeviceLostMidJobMeansFaultThenRecoveryWhenItReturns) {
  bench_->calibration_steps = 100000;
  ASSERT_EQ(call({{"cmd", "calibrate_axis"}})["class"], "ACCEPTED");
  std::this_thread::sleep_for(20ms);
  bench_->device_present = false;
  ASSERT_TRUE(wait_state(State::kFault));
  ASSERT_TRUE(events_.wait_for("FAULT", 2s));
  auto refused = call({{"cmd", "solve"}});
  EXPECT_EQ(refused["class"], "ERROR");
  EXPECT_NE(refused["message"].get<std::string>().find("fault"), std::string::npos);
  EXPECT_EQ(call({{"cmd", "status"}})["state"], "fault");
  std::this_thread::sleep_for(60ms);
  EXPECT_EQ(controller_->state(), State::kFault);  // still gone: no recovery
  EXPECT_GT(bench_->reconnects.load(), 0);
  bench_->device_present = true;
  ASSERT_TRUE(wait_state(State::kIdle));
  EXPECT_TRUE(events_.wait_for("RECOVERED", 2s));
  EXPECT_EQ(call({{"cmd", "status"}})["faults"]["recoveries"], 1);
}

TEST_F(ControllerTest, DeviceLostWhileIdleOrStreamingIsNoticed) {
  bench_->device_present = false;
  ASSERT_TRUE(wait_state(State::kFault));
  bench_->device_present = true;
  ASSERT_TRUE(wait_state(State::kIdle));

  ASSERT_EQ(call({{"cmd", "stream_start"}})["class"], "STREAM");
  std::this_thread::sleep_for(50ms);
  bench_->device_present = false;
  ASSERT_TRUE(wait_state(State::kFault));
  ASSERT_TRUE(events_.wait_for("STREAM_END", 2s));
  bench_->device_present = true;
  ASSERT_TRUE(wait_state(State::kIdle));
}

TEST_F(ControllerTest, UnknownCommandsAndBadFieldsAreNamed) {
  auto unknown = call({{"cmd", "dance"}});
  EXPECT_EQ(unknown["class"], "ERROR");
  EXPECT_NE(unknown["message"].get<std::string>().find("dance"), std::string::npos);
  auto bad = call({{"cmd", "solve"}, {"iters", "many"}});
  EXPECT_EQ(bad["class"], "ERROR");
  EXPECT_NE(bad["message"].get<std::string>().find("solve.iters"), std::string::npos);
  EXPECT_EQ(controller_->state(), State::kIdle);  // a refused request changes nothing
}

TEST_F(ControllerTest, SubscribeChangesTheSessionTopics) {
  auto r = call({{"cmd", "subscribe"}, {"events", {"frame", "fault"}}});
  EXPECT_EQ(r["class"], "SUBSCRIBED");
  EXPECT_EQ(session_.topics, (std::set<std::string>{"fault", "frame"}));
  call({{"cmd", "subscribe"}, {"events", {"frame"}}, {"enable", false}});
  EXPECT_EQ(session_.topics, (std::set<std::string>{"fault"}));
}

TEST_F(ControllerTest, ShutdownDuringAJobCancelsItCleanly) {
  bench_->calibration_steps = 100000;
  ASSERT_EQ(call({{"cmd", "calibrate_axis"}})["class"], "ACCEPTED");
  std::this_thread::sleep_for(20ms);
  const auto t = std::chrono::steady_clock::now();
  controller_->shutdown();
  EXPECT_LT(std::chrono::steady_clock::now() - t, 2s);
  auto done = events_.of("DONE");
  ASSERT_EQ(done.size(), 1u);
  EXPECT_EQ(done[0]["error"]["code"], "cancelled");
}

}  // namespace
}  // namespace fro::daemon
