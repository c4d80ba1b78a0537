// frod as a process on the simulated rig: load and faults ("Load and faults, tested").
//   - 50 clients poll status during streaming;
//   - malformed, oversized and half-sent requests each get an error reply, and frod keeps serving;
//   - a client vanishes mid-stream;
//   - SIGTERM during a calibration: a clean stop, the previous calibration file intact;
//   - the camera or the USB device vanishes: the fault state, and recovery when it returns (idle,
//     and in the middle of a calibration).
// And froctl's interactive axis calibration, driven through a pseudo-terminal as a person would.
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <stdlib.h>
#include <sys/ioctl.h>
#include <termios.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <filesystem>
#include <cstdio>
#include <fstream>
#include <optional>
#include <regex>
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
  // Sends a job request on `c` and reads until the job is under way (its first PROGRESS event).
  ::testing::AssertionResult start_job(Client& c, const nlohmann::json& request) {
    auto accepted = c.call(request, 10s);
    if (!accepted.ok()) return ::testing::AssertionFailure() << accepted.status().to_string();
    if ((*accepted)["class"] != "ACCEPTED") return ::testing::AssertionFailure() << accepted->dump();
    for (int i = 0; i < 100; ++i) {
      auto m = c.read(20s);
      if (!m.ok()) return ::testing::AssertionFailure() << m.status().to_string() << log();
      if ((*m)["class"] == "PROGRESS") return ::testing::AssertionSuccess();
    }
    return ::testing::AssertionFailure() << request.dump() << ": no PROGRESS in 100 messages";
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
  // Wait until it is under way (its first stage move), then stop the daemon.
  ASSERT_TRUE(start_job(*c, {{"cmd", "calibrate_axis"}}));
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

// The camera goes away in the middle of a calibration: the job ends with the device's error, frod
// enters the fault state (nothing is written), and comes back to idle when the camera returns.
TEST_F(Frod, CameraVanishingMidCalibrationEndsTheJobInTheFaultState) {
  start();
  auto c = client();
  ASSERT_TRUE(c);
  ASSERT_TRUE(start_job(*c, {{"cmd", "calibrate_color"}}));
  ASSERT_EQ(call({{"cmd", "sim_fault"}, {"device", "camera"}, {"action", "unplug"}})["class"], "SIM_FAULT");
  std::optional<nlohmann::json> done;
  for (int i = 0; i < 200 && !done; ++i) {
    auto m = c->read(30s);
    ASSERT_TRUE(m.ok()) << m.status().to_string() << log();
    if ((*m)["class"] == "DONE") done = *m;
  }
  ASSERT_TRUE(done) << log();
  EXPECT_FALSE((*done)["ok"].get<bool>()) << done->dump();
  EXPECT_EQ((*done)["error"]["code"], "disconnected") << done->dump();
  ASSERT_TRUE(wait_state("fault", 10s)) << log();
  EXPECT_NE(call({{"cmd", "status"}})["detail"].get<std::string>().find("camera"), std::string::npos);
  EXPECT_FALSE(fs::exists(calibration_));
  ASSERT_EQ(call({{"cmd", "sim_fault"}, {"device", "camera"}, {"action", "replug"}})["class"], "SIM_FAULT");
  ASSERT_TRUE(wait_state("idle", 15s)) << log();
  // And the camera works again: the calibration now runs to its end.
  auto again = c->call({{"cmd", "calibrate_color"}}, 10s);
  ASSERT_TRUE(again.ok()) << again.status().to_string();
  std::optional<nlohmann::json> second;
  for (int i = 0; i < 500 && !second; ++i) {
    auto m = c->read(60s);
    ASSERT_TRUE(m.ok()) << m.status().to_string() << log();
    if ((*m)["class"] == "DONE") second = *m;
  }
  ASSERT_TRUE(second);
  EXPECT_TRUE((*second)["ok"].get<bool>()) << second->dump();
  EXPECT_TRUE(fs::exists(calibration_));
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

// A program on the slave side of a pseudo-terminal: what it writes (stdout and stderr both) is read
// here, and bytes written here are its keyboard.
class PtyProcess {
 public:
  // Starts argv[0] with stdin, stdout and stderr on a new terminal. Empty on failure.
  static std::optional<PtyProcess> start(const std::vector<std::string>& argv) {
    const int master = ::posix_openpt(O_RDWR | O_NOCTTY | O_CLOEXEC);
    if (master < 0 || ::grantpt(master) != 0 || ::unlockpt(master) != 0) return std::nullopt;
    const std::string slave = ::ptsname(master);
    const pid_t pid = ::fork();
    if (pid < 0) return std::nullopt;
    if (pid == 0) {
      ::setsid();
      const int fd = ::open(slave.c_str(), O_RDWR);  // the session's controlling terminal
      if (fd < 0) ::_exit(126);
      ::dup2(fd, 0);
      ::dup2(fd, 1);
      ::dup2(fd, 2);
      std::vector<char*> args;
      for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
      args.push_back(nullptr);
      ::execv(args[0], args.data());
      ::_exit(127);
    }
    PtyProcess p;
    p.master_ = master;
    p.pid_ = pid;
    return p;
  }
  PtyProcess(PtyProcess&& o) noexcept : master_(std::exchange(o.master_, -1)), pid_(std::exchange(o.pid_, -1)), output_(std::move(o.output_)) {}
  ~PtyProcess() {
    if (pid_ > 0) {
      ::kill(pid_, SIGKILL);
      ::waitpid(pid_, nullptr, 0);
    }
    if (master_ >= 0) ::close(master_);
  }

  void type(const std::string& keys) { ASSERT_EQ(::write(master_, keys.data(), keys.size()), static_cast<ssize_t>(keys.size())); }
  // Reads until `pattern` matches the output after `from`; returns the match (empty on timeout).
  std::smatch wait_for(const std::regex& pattern, size_t& from, std::chrono::milliseconds timeout) {
    const auto end = std::chrono::steady_clock::now() + timeout;
    std::smatch m;
    for (;;) {
      searched_ = output_.substr(from);
      if (std::regex_search(searched_, m, pattern)) {
        from += static_cast<size_t>(m.position(0) + m.length(0));
        return m;
      }
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(end - std::chrono::steady_clock::now()).count();
      if (left <= 0 || !pump(static_cast<int>(left))) return std::smatch{};
    }
  }
  // Waits for the exit (reading what is left); the exit status, or -1 after the timeout.
  int wait_exit(std::chrono::milliseconds timeout) {
    const auto end = std::chrono::steady_clock::now() + timeout;
    while (std::chrono::steady_clock::now() < end) {
      int status = 0;
      pump(20);
      if (::waitpid(pid_, &status, WNOHANG) == pid_) {
        pid_ = -1;
        while (pump(20)) {
        }
        return status;
      }
    }
    return -1;
  }
  // The terminal's settings as the program left them (Linux reports the slave's through the master).
  termios settings() const {
    termios t{};
    ::tcgetattr(master_, &t);
    return t;
  }
  const std::string& output() const { return output_; }

 private:
  PtyProcess() = default;
  // Reads what is there within `ms`; false when nothing came (or the slave side closed).
  bool pump(int ms) {
    pollfd p{master_, POLLIN, 0};
    if (::poll(&p, 1, ms) <= 0) return false;
    char buf[4096];
    const ssize_t n = ::read(master_, buf, sizeof buf);
    if (n <= 0) return false;
    output_.append(buf, static_cast<size_t>(n));
    return true;
  }
  int master_ = -1;
  pid_t pid_ = -1;
  std::string output_, searched_;
};

// `froctl calibrate axis --interactive` in a terminal against frod: each key is sent to frod, which
// answers with the prompt after every key; Esc aborts and writes nothing; Enter accepts each angle
// and the fit is that of the positions the keys chose. The terminal is back to normal after either.
TEST_F(Frod, InteractiveAxisCalibrationRunsInATerminal) {
  const std::string froctl = bin_dir() + "/froctl";
  if (!fs::exists(froctl)) GTEST_SKIP() << "froctl is not built";
  start();
  const std::vector<std::string> argv = {froctl, "--socket", socket_, "calibrate", "axis", "--interactive", "--angles=-15,0,15", "--json"};
  const std::regex prompt(R"(angle (\d)/3 \([^)]*\): front cross at \((-?[0-9.]+), (-?[0-9.]+)\), step (fine|coarse))");
  const auto long_wait = 90s;  // the first prompt follows the layers' focus sweeps

  {  // Esc at the first angle: aborted, nothing written, frod idle again.
    std::optional<PtyProcess> p = PtyProcess::start(argv);
    if (!p) GTEST_SKIP() << "no pseudo-terminal here (posix_openpt, grantpt or unlockpt failed)";
    size_t at = 0;
    ASSERT_FALSE(p->wait_for(prompt, at, long_wait).empty()) << p->output() << log();
    p->type("\x1b");
    const int rc = p->wait_exit(30s);
    ASSERT_NE(rc, -1) << p->output();
    EXPECT_EQ(WEXITSTATUS(rc), 1) << p->output();
    EXPECT_NE(p->output().find("aborted"), std::string::npos) << p->output();
    EXPECT_TRUE(p->settings().c_lflag & ICANON) << "the terminal was left in raw mode";
    EXPECT_TRUE(p->settings().c_lflag & ECHO) << "the terminal was left without echo";
    EXPECT_TRUE(wait_state("idle", 10s)) << log();
    EXPECT_FALSE(fs::exists(calibration_));
  }

  std::optional<PtyProcess> p = PtyProcess::start(argv);
  ASSERT_TRUE(p);
  size_t at = 0;
  std::vector<double> start_x, start_y;
  for (int angle = 1; angle <= 3; ++angle) {
    std::smatch m = p->wait_for(prompt, at, long_wait);
    ASSERT_FALSE(m.empty()) << "no prompt for angle " << angle << ":\n" << p->output() << log();
    ASSERT_EQ(std::stoi(m[1]), angle);
    ASSERT_EQ(m[4], "fine");
    const double x = std::stod(m[2]), y = std::stod(m[3]);
    start_x.push_back(x);
    start_y.push_back(y);
    // Right (a fine step), Shift+Left (a coarse step), Tab (coarse steps), Right, Up, Down: each
    // key's prompt must come back before the next key, showing where the cross now is.
    struct Press {
      const char* bytes;
      double x, y;
      const char* step;
    };
    const Press presses[] = {{"\x1b[C", x + 0.05, y, "fine"},   {"\x1b[1;2D", x - 0.95, y, "fine"}, {"\t", x - 0.95, y, "coarse"},
                             {"\x1b[C", x + 0.05, y, "coarse"}, {"\x1b[A", x + 0.05, y - 1, "coarse"}, {"\x1b[B", x + 0.05, y, "coarse"}};
    for (const Press& k : presses) {
      p->type(k.bytes);
      std::smatch after = p->wait_for(prompt, at, 30s);
      ASSERT_FALSE(after.empty()) << "no prompt after a key at angle " << angle << ":\n" << p->output();
      EXPECT_EQ(std::stoi(after[1]), angle);
      EXPECT_NEAR(std::stod(after[2]), k.x, 0.006) << p->output();
      EXPECT_NEAR(std::stod(after[3]), k.y, 0.006) << p->output();
      EXPECT_EQ(after[4], k.step);
    }
    p->type("\r");
  }
  const int rc = p->wait_exit(60s);
  ASSERT_NE(rc, -1) << p->output();
  ASSERT_EQ(WEXITSTATUS(rc), 0) << p->output() << log();
  EXPECT_TRUE(p->settings().c_lflag & ICANON) << "the terminal was left in raw mode";
  // The one JSON object froctl prints (after the terminal's status lines).
  const std::string& out = p->output();
  const size_t json_at = out.find("{\"");
  ASSERT_NE(json_at, std::string::npos) << out;
  nlohmann::json result = nlohmann::json::parse(out.substr(json_at, out.find('\n', json_at) - json_at), nullptr, false);
  ASSERT_TRUE(result.is_object()) << out;
  EXPECT_EQ(result["class"], "CALIBRATE_AXIS");
  EXPECT_EQ(result["method"], "cross_marks_interactive");
  ASSERT_EQ(result["measurements"].size(), 3u) << result.dump();
  for (size_t i = 0; i < 3; ++i) {
    const nlohmann::json& m = result["measurements"][i];
    EXPECT_EQ(m["loop_steps"], 5) << m.dump();  // Tab changes the step, not the cross
    EXPECT_NEAR(m["front_cross_px"][0].get<double>(), start_x[i] + 0.05, 0.006) << m.dump();
    EXPECT_NEAR(m["front_cross_px"][1].get<double>(), start_y[i], 0.006) << m.dump();
  }
  EXPECT_GT(result["traced"]["axis_mm"]["value"].get<double>(), 20.0);
  EXPECT_LT(result["traced"]["axis_mm"]["value"].get<double>(), 50.0);
  Result<CalibrationFile> file = read_calibration_file(calibration_);
  ASSERT_TRUE(file.ok()) << file.status().to_string();
  ASSERT_TRUE(file->axis.has_value());
  EXPECT_EQ(file->axis->method, "cross_marks_interactive");
  EXPECT_EQ(state(), "idle");
}

}  // namespace
}  // namespace fro::daemon
