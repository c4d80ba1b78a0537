// frod as a process on the simulated rig: load and faults ("Load and faults, tested").
//   - 50 clients poll status during streaming;
//   - malformed, oversized and half-sent requests each get an error reply, and frod keeps serving;
//   - a client vanishes mid-stream;
//   - SIGTERM during a calibration: a clean stop, the previous calibration file intact;
//   - the camera or the USB device vanishes: the fault state, and recovery when it returns.
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <filesystem>
#include <fstream>
#include <thread>

#include <gtest/gtest.h>

#include "core/atomic_file.h"
#include "core/calibration_file.h"
#include "daemon/client.h"

namespace fro::daemon {
namespace {

using namespace std::chrono_literals;
namespace fs = std::filesystem;

std::string bin_dir() {
  const char* env = std::getenv("FRO_BIN_DIR");
  return env ? env : FRO_BINARY_DIR "/bin";
}

// A small, quick simulated rig: a fast stage clock and a coarse retina keep each test to seconds.
std::string test_config(const std::string& calibration_file) {
  return R"({
  "rig_id": "sim-test",
  "layers": [
    {"depth_d": 1.0, "panel": "sim:0", "res": [700, 350], "fov_deg": [38, 19]},
    {"depth_d": 0.4, "panel": "sim:1", "res": [700, 350], "fov_deg": [38, 19]}
  ],
  "camera": {"uri": "sim:"},
  "stage": {"uri": "sim:", "home_on_open": true},
  "eye": {"pupil_samples": 3, "retina_res": [175, 88]},
  "solver": {"preset": "realtime", "iters": 2, "gazes_deg": [-10, 0, 10], "focus_d": [0.4, 1.0]},
  "stream": {"fps": 10, "queue_depth": 2},
  "calibration_file": ")" + calibration_file + R"(",
  "sim_stage_speedup": 20
})";
}

class Frod : public ::testing::Test {
 protected:
  void SetUp() override {
    frod_ = bin_dir() + "/frod";
    if (!fs::exists(frod_)) GTEST_SKIP() << "frod is not built at " << frod_ << " (build the frod target)";
    dir_ = fs::temp_directory_path() / ("frod-test-" + std::to_string(::getpid()) + "-" +
                                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    socket_ = (dir_ / "s.sock").string();
    if (socket_.size() > 100) {
      dir_ = fs::temp_directory_path() / ("frod-" + std::to_string(::getpid()));
      fs::create_directories(dir_);
      socket_ = (dir_ / "s.sock").string();
    }
    calibration_ = (dir_ / "calibration.json").string();
    ASSERT_TRUE(write_file_atomic((dir_ / "rig.json").string(), test_config(calibration_)).ok());
  }
  void TearDown() override {
    stop(SIGTERM);
    fs::remove_all(dir_);
  }

  void start() {
    pid_ = ::fork();
    ASSERT_GE(pid_, 0);
    if (pid_ == 0) {
      const std::string log = (dir_ / "frod.log").string();
      FILE* f = std::freopen(log.c_str(), "w", stderr);
      (void)f;
      ::execl(frod_.c_str(), frod_.c_str(), "--config", (dir_ / "rig.json").c_str(), "--socket", socket_.c_str(), nullptr);
      ::_exit(127);
    }
    for (int i = 0; i < 300; ++i) {
      if (Result<std::unique_ptr<Client>> c = Client::connect_unix(socket_, 500ms); c.ok()) return;
      int status = 0;
      if (::waitpid(pid_, &status, WNOHANG) == pid_) {
        pid_ = -1;
        FAIL() << "frod exited at start: " << log();
      }
      std::this_thread::sleep_for(50ms);
    }
    FAIL() << "frod did not answer within 15 s: " << log();
  }

  // Sends `sig` and returns the exit status (or -1 when it did not exit within 10 s).
  int stop(int sig) {
    if (pid_ <= 0) return -1;
    ::kill(pid_, sig);
    for (int i = 0; i < 200; ++i) {
      int status = 0;
      if (::waitpid(pid_, &status, WNOHANG) == pid_) {
        pid_ = -1;
        return status;
      }
      std::this_thread::sleep_for(50ms);
    }
    ::kill(pid_, SIGKILL);
    ::waitpid(pid_, nullptr, 0);
    pid_ = -1;
    return -1;
  }

  std::unique_ptr<Client> client() {
    auto c = Client::connect_unix(socket_);
    EXPECT_TRUE(c.ok()) << c.status().to_string();
    return c.ok() ? std::move(*c) : nullptr;
  }
  nlohmann::json call(const nlohmann::json& body, std::chrono::milliseconds timeout = 10s) {
    auto c = client();
    if (!c) return nullptr;
    auto r = c->call(body, timeout);
    EXPECT_TRUE(r.ok()) << body.dump() << ": " << r.status().to_string();
    return r.ok() ? *r : nlohmann::json(nullptr);
  }
  std::string state() {
    auto s = call({{"cmd", "status"}});
    return s.is_object() ? s.value("state", "") : "";
  }
  bool wait_state(const std::string& want, std::chrono::milliseconds timeout) {
    const auto end = std::chrono::steady_clock::now() + timeout;
    while (std::chrono::steady_clock::now() < end) {
      if (state() == want) return true;
      std::this_thread::sleep_for(50ms);
    }
    return false;
  }
  std::string log() {
    std::ifstream f(dir_ / "frod.log");
    return std::string(std::istreambuf_iterator<char>(f), {});
  }

  std::string frod_, socket_, calibration_;
  fs::path dir_;
  pid_t pid_ = -1;
};

TEST_F(Frod, FiftyClientsPollStatusDuringStreamingAndOneVanishesMidStream) {
  start();
  ASSERT_EQ(call({{"cmd", "load_scene"}, {"path", "builtin:fig4"}})["class"], "SCENE");
  auto started = call({{"cmd", "stream_start"}, {"duration_s", 30}});
  ASSERT_EQ(started["class"], "STREAM") << started.dump();

  // A subscriber that vanishes with frame events in flight.
  {
    auto watcher = client();
    ASSERT_TRUE(watcher->call({{"cmd", "subscribe"}, {"events", {"frame"}}}, 5s).ok());
    auto frame = watcher->read(20s);
    ASSERT_TRUE(frame.ok()) << frame.status().to_string() << log();
    EXPECT_EQ((*frame)["class"], "FRAME");
  }

  std::atomic<int> ok{0}, streaming{0};
  std::vector<std::thread> pollers;
  for (int t = 0; t < 50; ++t) {
    pollers.emplace_back([&] {
      auto c = Client::connect_unix(socket_);
      if (!c.ok()) return;
      bool all = true;
      for (int i = 0; i < 10 && all; ++i) {
        auto s = (*c)->call({{"cmd", "status"}}, 10s);
        all = s.ok() && (*s)["class"] == "STATUS";
        if (all && (*s)["state"] == "streaming") ++streaming;
        std::this_thread::sleep_for(20ms);
      }
      if (all) ++ok;
    });
  }
  for (auto& t : pollers) t.join();
  EXPECT_EQ(ok.load(), 50);
  EXPECT_GT(streaming.load(), 400);  // the stream kept running under the load
  auto stopped = call({{"cmd", "stream_stop"}});
  ASSERT_EQ(stopped["class"], "STREAM");
  EXPECT_GT(stopped["stats"]["presented"].get<int>(), 0) << stopped.dump();
  EXPECT_EQ(state(), "idle");
  EXPECT_EQ(WEXITSTATUS(stop(SIGTERM)), 0);
}

TEST_F(Frod, BadRequestsGetErrorsAndFrodKeepsServing) {
  start();
  auto c = client();
  ASSERT_TRUE(c);
  const std::string oversized = "{\"cmd\":\"status\",\"pad\":\"" + std::string(100000, 'x') + "\"}\n";
  for (const std::string& bad : {std::string("garbage\n"), std::string("{\"cmd\":\"status\"\n"), oversized,
                                 std::string("{\"cmd\":\"solve\",\"iters\":\"many\"}\n"), std::string("{\"cmd\":\"fly\"}\n")}) {
    ASSERT_TRUE(c->send_raw(bad).ok());
    auto r = c->read(5s);
    ASSERT_TRUE(r.ok()) << r.status().to_string();
    EXPECT_EQ((*r)["class"], "ERROR") << bad.substr(0, 60);
  }
  // Half-sent: the first part of a request, then nothing. frod answers after its timeout.
  ASSERT_TRUE(c->send_raw("{\"cmd\":\"sta").ok());
  auto half = c->read(5s);
  ASSERT_TRUE(half.ok()) << half.status().to_string();
  EXPECT_EQ((*half)["code"], "protocol_error");
  EXPECT_EQ(state(), "idle");
}

TEST_F(Frod, SigtermDuringCalibrationStopsCleanlyAndKeepsThePreviousCalibrationFile) {
  CalibrationFile previous;
  previous.rig_id = "sim-test";
  AxisCalibration axis;
  axis.method = "cross_marks_auto";
  axis.traced.model = "traced";
  axis.traced.axis_distance_mm = {35.123, 0.01};
  axis.eq1.model = "eq1";
  previous.axis = axis;
  ASSERT_TRUE(write_calibration_file(calibration_, previous).ok());
  Result<std::string> before = read_file(calibration_);
  ASSERT_TRUE(before.ok());

  start();
  auto c = client();
  ASSERT_TRUE(c);
  auto accepted = c->call({{"cmd", "calibrate_axis"}}, 10s);
  ASSERT_TRUE(accepted.ok()) << accepted.status().to_string();
  ASSERT_EQ((*accepted)["class"], "ACCEPTED");
  // Wait until it is under way (its first stage move), then stop the daemon.
  bool under_way = false;
  for (int i = 0; i < 100 && !under_way; ++i) {
    auto m = c->read(20s);
    ASSERT_TRUE(m.ok()) << m.status().to_string() << log();
    under_way = (*m)["class"] == "PROGRESS";
  }
  ASSERT_TRUE(under_way);
  const int status = stop(SIGTERM);
  ASSERT_NE(status, -1) << "frod did not stop within 10 s of SIGTERM: " << log();
  EXPECT_TRUE(WIFEXITED(status)) << log();
  EXPECT_EQ(WEXITSTATUS(status), 0) << log();
  EXPECT_NE(log().find("stopped cleanly"), std::string::npos) << log();
  Result<std::string> after = read_file(calibration_);
  ASSERT_TRUE(after.ok());
  EXPECT_EQ(*after, *before);  // byte for byte: the cancelled calibration wrote nothing
  EXPECT_FALSE(fs::exists(socket_));  // the socket file is removed on a clean stop
}

TEST_F(Frod, CameraAndStageVanishingMeanFaultAndRecovery) {
  start();
  for (const std::string device : {"camera", "stage"}) {
    auto r = call({{"cmd", "sim_fault"}, {"device", device}, {"action", "unplug"}});
    ASSERT_EQ(r["class"], "SIM_FAULT") << r.dump();
    ASSERT_TRUE(wait_state("fault", 10s)) << device << ": " << log();
    auto s = call({{"cmd", "status"}});
    EXPECT_NE(s["detail"].get<std::string>().find(device), std::string::npos) << s.dump();
    // Work is refused while in the fault, with the reason.
    auto c = client();
    auto refused = c->call({{"cmd", "calibrate_color"}}, 5s);
    ASSERT_FALSE(refused.ok());
    EXPECT_NE(refused.status().message().find("fault"), std::string::npos);
    call({{"cmd", "sim_fault"}, {"device", device}, {"action", "replug"}});
    ASSERT_TRUE(wait_state("idle", 15s)) << device << ": " << log();
  }
  auto s = call({{"cmd", "status"}});
  EXPECT_EQ(s["faults"]["count"], 2);
  EXPECT_EQ(s["faults"]["recoveries"], 2);
}

TEST_F(Frod, FroctlSpeaksForEveryRequestAndFailsCleanlyWithoutADaemon) {
  const std::string froctl = bin_dir() + "/froctl";
  if (!fs::exists(froctl)) GTEST_SKIP() << "froctl is not built";
  const std::string out = (dir_ / "out.json").string();
  // No daemon: a clear error on stderr and exit 1.
  int rc = std::system((froctl + " --socket " + socket_ + " status --json > " + out + " 2>/dev/null").c_str());
  EXPECT_EQ(WEXITSTATUS(rc), 1);
  start();
  rc = std::system((froctl + " --socket " + socket_ + " status --json > " + out).c_str());
  ASSERT_EQ(WEXITSTATUS(rc), 0);
  Result<std::string> text = read_file(out);
  ASSERT_TRUE(text.ok());
  auto j = nlohmann::json::parse(*text);
  EXPECT_EQ(j["class"], "STATUS");
  EXPECT_EQ(j["state"], "idle");
  rc = std::system((froctl + " --socket " + socket_ + " stage move 5 --json > " + out).c_str());
  ASSERT_EQ(WEXITSTATUS(rc), 0) << log();
  j = nlohmann::json::parse(*read_file(out));
  EXPECT_EQ(j["class"], "STAGE");
  EXPECT_NEAR(j["end_deg"].get<double>(), 5.0, 0.05);
}

}  // namespace
}  // namespace fro::daemon
