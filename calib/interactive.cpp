#include "calib/interactive.h"

#include <poll.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>

namespace fro::calib {

Key decode_key(unsigned char first, const ByteSource& next) {
  using namespace std::chrono_literals;
  switch (first) {
    case '\r':
    case '\n':
      return Key::kEnter;
    case '\t':
    case 'c':
    case 'C':
      return Key::kToggleStep;
    case 'q':
    case 'Q':
    case 0x03:  // Ctrl-C: raw mode delivers it as a byte
      return Key::kAbort;
    case 0x1b:
      break;
    default:
      return Key::kOther;
  }
  // Esc: alone, or the start of CSI "ESC [ A" / SS3 "ESC O A" / "ESC [ 1 ; 2 A" (Shift).
  auto b1 = next(50ms);
  if (!b1) return Key::kAbort;
  if (*b1 != '[' && *b1 != 'O') return Key::kAbort;
  bool shift = false;
  auto b2 = next(50ms);
  if (!b2) return Key::kOther;
  if (*b2 == '1') {
    auto semi = next(50ms), mod = next(50ms);
    if (!semi || *semi != ';' || !mod) return Key::kOther;
    shift = *mod == '2';
    b2 = next(50ms);
    if (!b2) return Key::kOther;
  }
  switch (*b2) {
    case 'A': return shift ? Key::kShiftUp : Key::kUp;
    case 'B': return shift ? Key::kShiftDown : Key::kDown;
    case 'C': return shift ? Key::kShiftRight : Key::kRight;
    case 'D': return shift ? Key::kShiftLeft : Key::kLeft;
    default: return Key::kOther;
  }
}

Result<std::unique_ptr<Terminal>> Terminal::open() {
  const int fd = STDIN_FILENO;
  if (!::isatty(fd)) return FailedPrecondition("--interactive needs a terminal on stdin (run it in a terminal, or under tmux)");
  termios saved{};
  if (::tcgetattr(fd, &saved) != 0) return ErrnoError("cannot read the terminal settings of", "stdin", errno);
  termios raw = saved;
  raw.c_lflag &= static_cast<tcflag_t>(~(ICANON | ECHO | ISIG | IEXTEN));
  raw.c_iflag &= static_cast<tcflag_t>(~(IXON | ICRNL));
  raw.c_cc[VMIN] = 1;
  raw.c_cc[VTIME] = 0;
  if (::tcsetattr(fd, TCSANOW, &raw) != 0) return ErrnoError("cannot put into raw mode the terminal", "stdin", errno);
  return std::unique_ptr<Terminal>(new Terminal(fd, saved));
}

Terminal::~Terminal() {
  ::tcsetattr(fd_, TCSANOW, &saved_);
  std::fputs("\n", stderr);
}

Result<Key> Terminal::read_key(std::chrono::milliseconds timeout) {
  auto next = [this](std::chrono::milliseconds t) -> std::optional<unsigned char> {
    pollfd p{fd_, POLLIN, 0};
    int n = ::poll(&p, 1, static_cast<int>(t.count()));
    if (n <= 0) return std::nullopt;
    unsigned char c;
    if (::read(fd_, &c, 1) != 1) return std::nullopt;
    return c;
  };
  auto first = next(timeout);
  if (!first) return Timeout("no key within " + std::to_string(timeout.count() / 1000) + " s");
  return decode_key(*first, next);
}

void Terminal::status(const std::string& line) {
  std::fprintf(stderr, "\r\033[K%s", line.c_str());
  std::fflush(stderr);
}

InteractiveAligner::InteractiveAligner(Terminal& t)
    : keys_([this, &t] { return t.read_key(std::chrono::duration_cast<std::chrono::milliseconds>(key_timeout)); }),
      status_([&t](const std::string& s) { t.status(s); }) {}

Result<AlignResult> InteractiveAligner::align(AxisCalibrationRun& run, const AlignRequest& rq) {
  AlignResult r;
  r.front_px = rq.front_start_px;
  bool coarse = false;
  const cv::Point2d gain = run.camera_per_front_px();
  for (;;) {
    if (measure_each_move) {
      FRO_ASSIGN_OR_RETURN(cv::Point2d seen, run.measure_front(r.front_px, rq.back_seen_camera_px));
      const cv::Point2d sep = rq.back_seen_camera_px - seen;
      r.overlap_error_camera_px = std::hypot(sep.x, sep.y);
    }
    FRO_RETURN_IF_ERROR(run.show_crosses(r.front_px, rq.back_px));
    char line[240];
    std::snprintf(line, sizeof line,
                  "angle %d/%d (%+.2f deg): front cross at (%.2f, %.2f), step %s; camera sees them %.2f camera px "
                  "(%.2f panel px) apart. Arrows move, Tab fine/coarse, Enter accepts, Esc aborts",
                  rq.index + 1, rq.count, rq.stage_angle_deg, r.front_px.x, r.front_px.y, coarse ? "coarse" : "fine",
                  r.overlap_error_camera_px, r.overlap_error_camera_px / std::max(gain.x, gain.y));
    status_(line);
    FRO_ASSIGN_OR_RETURN(Key k, keys_());
    const double step = coarse ? coarse_step_px : fine_step_px;
    switch (k) {
      case Key::kLeft: r.front_px.x -= step; break;
      case Key::kRight: r.front_px.x += step; break;
      case Key::kUp: r.front_px.y -= step; break;  // up on the panel: rows grow downward
      case Key::kDown: r.front_px.y += step; break;
      case Key::kShiftLeft: r.front_px.x -= coarse_step_px; break;
      case Key::kShiftRight: r.front_px.x += coarse_step_px; break;
      case Key::kShiftUp: r.front_px.y -= coarse_step_px; break;
      case Key::kShiftDown: r.front_px.y += coarse_step_px; break;
      case Key::kToggleStep: coarse = !coarse; break;
      case Key::kEnter: return r;
      case Key::kAbort: return Cancelled("interactive axis calibration aborted at stage " + std::to_string(rq.stage_angle_deg) + " deg");
      case Key::kOther: continue;
    }
    if (k != Key::kToggleStep) ++r.steps;
  }
}

}  // namespace fro::calib
