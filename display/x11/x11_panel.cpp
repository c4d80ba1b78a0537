#include "display/x11/x11_panel.h"

#include <dlfcn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <mutex>
#include <regex>
#include <thread>

#include <opencv2/highgui.hpp>
#include <opencv2/imgcodecs.hpp>

#include "display/x11/x11_probe.h"

namespace fro::display::x11 {

namespace {

constexpr const char* kForm = "x11:[DISPLAY]@X,Y,WxH, e.g. x11::99@0,0,700x350";

// highgui has one X connection and one GUI thread per process; this is that process-wide state.
struct Session {
  std::mutex mutex;
  std::string display;  // the display highgui was pointed at; empty until the first panel
  std::thread::id owner;
  bool pending = false;  // an imshow waits for the event loop to paint it
  int next_id = 0;
  int open_windows = 0;
};
Session& session() {
  static Session s;
  return s;
}

// One turn of Qt's event loop. highgui's waitKey(1) spins the loop for a whole millisecond (it
// waits for a 1 ms timer); QCoreApplication::processEvents(AllEvents) paints what imshow queued
// and returns (0.7 ms against 3.0 ms for two 700x350 panels under Xvfb, screenshots identical).
// Debian's OpenCV links Qt 5 but ships no Qt headers, so the static function is found by its
// Itanium-mangled name in the loaded libQt5Core (QFlags<> is one int, passed as one); when it is
// absent (another highgui backend) waitKey(1) does the turn.
using ProcessEvents = void (*)(int flags);
ProcessEvents qt_process_events() {
  static const ProcessEvents fn = reinterpret_cast<ProcessEvents>(
      dlsym(RTLD_DEFAULT, "_ZN16QCoreApplication13processEventsE6QFlagsIN10QEventLoop17ProcessEventsFlagEE"));
  return fn;
}

void turn_event_loop() {
  if (ProcessEvents fn = qt_process_events()) fn(0);  // QEventLoop::AllEvents
  else cv::waitKey(1);
}

Status check_thread(const Session& s) {
  if (std::this_thread::get_id() != s.owner)
    return FailedPrecondition("x11 panel: used from a thread other than the one that opened the first x11 panel "
                              "(highgui's Qt event loop belongs to that thread)");
  return Status::Ok();
}

// Runs a program with arguments (no shell), returns its exit status.
Status run_program(const std::vector<std::string>& argv) {
  std::vector<char*> args;
  for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  const pid_t pid = fork();
  if (pid < 0) return ErrnoError("fork for", argv[0], errno);
  if (pid == 0) {
    execv(args[0], args.data());
    _exit(127);
  }
  int status = 0;
  while (waitpid(pid, &status, 0) < 0)
    if (errno != EINTR) return ErrnoError("waitpid for", argv[0], errno);
  if (!WIFEXITED(status) || WEXITSTATUS(status) != 0)
    return IoError(argv[0] + " failed (exit status " + std::to_string(WIFEXITED(status) ? WEXITSTATUS(status) : -1) + ")");
  return Status::Ok();
}

class X11Panel final : public Panel {
 public:
  X11Panel(std::string window, cv::Rect rect) : window_(std::move(window)), rect_(rect) {}
  ~X11Panel() override {
    std::lock_guard lock(session().mutex);
    --session().open_windows;
    try {
      cv::destroyWindow(window_);
      cv::waitKey(1);
    } catch (const cv::Exception&) {  // closing a window that is already gone is fine
    }
  }

  cv::Size size() const override { return rect_.size(); }

  Status show(const cv::Mat& encoded_bgr8) override {
    if (encoded_bgr8.type() != CV_8UC3 || encoded_bgr8.size() != rect_.size())
      return InvalidArgument("x11 panel " + window_ + ": expected a CV_8UC3 " + std::to_string(rect_.width) + "x" +
                             std::to_string(rect_.height) + " frame, got type " + std::to_string(encoded_bgr8.type()) + " " +
                             std::to_string(encoded_bgr8.cols) + "x" + std::to_string(encoded_bgr8.rows));
    Session& s = session();
    std::lock_guard lock(s.mutex);
    FRO_RETURN_IF_ERROR(check_thread(s));
    try {
      cv::imshow(window_, encoded_bgr8);  // copies the frame; Qt paints it in the event loop (commit)
    } catch (const cv::Exception& e) {
      return DeviceError("x11 panel " + window_ + ": imshow failed: " + e.what());
    }
    s.pending = true;
    return Status::Ok();
  }

  Status commit() override {
    Session& s = session();
    std::lock_guard lock(s.mutex);
    FRO_RETURN_IF_ERROR(check_thread(s));
    // One turn of the event loop paints every window shown since the last one, so the panels of a
    // frame appear together and the second panel's commit costs nothing.
    if (!s.pending) return Status::Ok();
    try {
      turn_event_loop();
    } catch (const cv::Exception& e) {
      return DeviceError("x11 panel " + window_ + ": event loop failed: " + e.what());
    }
    s.pending = false;
    return Status::Ok();
  }

 private:
  std::string window_;
  cv::Rect rect_;
};

}  // namespace

Result<X11PanelSpec> parse_x11_uri(const std::string& rest) {
  const std::string uri = "x11:" + rest;
  const auto at = rest.rfind('@');
  if (at == std::string::npos) return InvalidArgument("panel URI '" + uri + "': no '@X,Y,WxH' rectangle (expected " + kForm + ")");
  X11PanelSpec spec;
  spec.display = rest.substr(0, at);
  static const std::regex kDisplay(R"(^[A-Za-z0-9._-]*:[0-9]+(\.[0-9]+)?$)");
  if (!spec.display.empty() && !std::regex_match(spec.display, kDisplay))
    return InvalidArgument("panel URI '" + uri + "': '" + spec.display + "' is not an X display name like :99 or host:0.1 (expected " +
                           kForm + ")");
  static const std::regex kRect(R"(^([0-9]{1,5}),([0-9]{1,5}),([0-9]{1,5})x([0-9]{1,5})$)");
  std::smatch m;
  const std::string rect = rest.substr(at + 1);
  if (!std::regex_match(rect, m, kRect))
    return InvalidArgument("panel URI '" + uri + "': rectangle '" + rect + "' is not X,Y,WxH in whole pixels (expected " + kForm + ")");
  spec.rect = {std::stoi(m[1]), std::stoi(m[2]), std::stoi(m[3]), std::stoi(m[4])};
  if (spec.rect.width < 1 || spec.rect.height < 1 || spec.rect.width > 16384 || spec.rect.height > 16384)
    return InvalidArgument("panel URI '" + uri + "': the panel must be 1..16384 px per side, got " + std::to_string(spec.rect.width) +
                           "x" + std::to_string(spec.rect.height));
  return spec;
}

Result<std::unique_ptr<Panel>> open_x11_panel(const X11PanelSpec& spec) {
  std::string display = spec.display;
  if (display.empty()) {
    const char* env = std::getenv("DISPLAY");
    if (env == nullptr || *env == '\0')
      return InvalidArgument("x11 panel: the URI names no display and DISPLAY is unset (name one: x11::99@0,0,700x350)");
    display = env;
  }
  Session& s = session();
  std::lock_guard lock(s.mutex);
  if (!s.display.empty() && s.display != display)
    return Unsupported("x11 panel on display '" + display + "': this process already drives display '" + s.display +
                       "' (highgui holds one X connection per process)");
  if (!s.display.empty()) FRO_RETURN_IF_ERROR(check_thread(s));
  const XScreenInfo screen = probe_display(display);
  if (!screen.reachable)
    return NotFound("x11 panel: X display '" + display + "' cannot be opened (is the X server running, e.g. under xvfb-run?)");
  const cv::Rect r = spec.rect;
  if (r.x + r.width > screen.width || r.y + r.height > screen.height)
    return OutOfRange("x11 panel: rectangle " + std::to_string(r.x) + "," + std::to_string(r.y) + "," + std::to_string(r.width) + "x" +
                      std::to_string(r.height) + " does not fit the screen of display '" + display + "' (" +
                      std::to_string(screen.width) + "x" + std::to_string(screen.height) + ")");
  if (screen.depth < 24)
    return Unsupported("x11 panel: display '" + display + "' has depth " + std::to_string(screen.depth) +
                       "; 8 bits per channel need a 24-bit screen");
  if (s.display.empty()) {
    // Qt reads DISPLAY when highgui creates its application, on the first window.
    setenv("DISPLAY", display.c_str(), 1);
    s.display = display;
    s.owner = std::this_thread::get_id();
  }
  const std::string window = "fro panel " + std::to_string(s.next_id++) + " @" + std::to_string(r.x) + "," + std::to_string(r.y);
  try {
    cv::namedWindow(window, cv::WINDOW_NORMAL | cv::WINDOW_FREERATIO | cv::WINDOW_GUI_NORMAL);
    cv::resizeWindow(window, r.width, r.height);
    cv::moveWindow(window, r.x, r.y);
    cv::setWindowProperty(window, cv::WND_PROP_FULLSCREEN, cv::WINDOW_FULLSCREEN);
    cv::imshow(window, cv::Mat(r.height, r.width, CV_8UC3, cv::Scalar::all(0)));
    cv::waitKey(1);
  } catch (const cv::Exception& e) {
    return DeviceError("x11 panel: cannot create window '" + window + "' on display '" + display + "': " + e.what());
  }
  ++s.open_windows;
  return std::unique_ptr<Panel>(new X11Panel(window, r));
}

Status pump_events(std::chrono::milliseconds duration) {
  const auto end = std::chrono::steady_clock::now() + duration;
  Session& s = session();
  while (std::chrono::steady_clock::now() < end) {
    {
      std::lock_guard lock(s.mutex);
      if (s.open_windows == 0) break;
      FRO_RETURN_IF_ERROR(check_thread(s));
      try {
        cv::waitKey(10);
      } catch (const cv::Exception& e) {
        return DeviceError(std::string("x11 panels: event loop failed: ") + e.what());
      }
      s.pending = false;
    }
  }
  const auto left = end - std::chrono::steady_clock::now();
  if (left > std::chrono::milliseconds(0)) std::this_thread::sleep_for(left);
  return Status::Ok();
}

Result<cv::Mat> capture_screen(const std::string& display) {
  const std::string xwd = "/usr/bin/xwd", convert = "/usr/bin/convert";
  for (const auto& tool : {xwd, convert})
    if (access(tool.c_str(), X_OK) != 0) return Unsupported("capture_screen: " + tool + " is not installed (x11-apps, imagemagick)");
  std::error_code ec;
  const auto base = std::filesystem::temp_directory_path(ec);
  if (ec) return IoError("capture_screen: no temporary folder: " + ec.message());
  std::string tmpl = (base / "fro-screenshot-XXXXXX").string();
  if (mkdtemp(tmpl.data()) == nullptr) return ErrnoError("mkdtemp", tmpl, errno);
  const std::string dump = tmpl + "/root.xwd", png = tmpl + "/root.png";
  Status st = run_program({xwd, "-root", "-silent", "-display", display, "-out", dump});
  if (st.ok()) st = run_program({convert, "xwd:" + dump, "png:" + png});
  cv::Mat img;
  if (st.ok()) {
    img = cv::imread(png, cv::IMREAD_COLOR);
    if (img.empty()) st = ParseError("capture_screen: " + png + " could not be read back");
  }
  std::filesystem::remove_all(tmpl, ec);
  if (!st.ok()) return st.with_context("capture_screen of display '" + display + "'");
  return img;
}

}  // namespace fro::display::x11
