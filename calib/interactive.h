// The interactive axis calibration: a person moves the front cross with the arrow keys until the
// two crosses overlap, at each stage angle, then the same fit as the automatic mode.
//
// Keys: arrows move by the current step (fine 0.05 px, coarse 1 px); Shift+arrow moves one coarse
// step; Tab or 'c' switches fine/coarse; Enter accepts the angle; Esc (or q, or Ctrl-C) aborts.
// The terminal is put in raw mode with termios and restored when the Terminal goes away, whatever
// happens in between.
#pragma once

#include <chrono>
#include <functional>
#include <memory>
#include <string>

#include <termios.h>

#include "calib/axis_calibration.h"
#include "core/status.h"

namespace fro::calib {

enum class Key { kLeft, kRight, kUp, kDown, kShiftLeft, kShiftRight, kShiftUp, kShiftDown, kToggleStep, kEnter, kAbort, kOther };

// Decodes one key from the bytes of a terminal: `next_byte(timeout)` returns the next byte, or
// nothing after the timeout (an Esc followed by nothing is Esc, not the start of a sequence).
using ByteSource = std::function<std::optional<unsigned char>(std::chrono::milliseconds timeout)>;
Key decode_key(unsigned char first, const ByteSource& next_byte);

class Terminal {
 public:
  // stdin must be a terminal (FailedPrecondition otherwise); it goes into raw mode.
  static Result<std::unique_ptr<Terminal>> open();
  ~Terminal();
  Terminal(const Terminal&) = delete;
  Terminal& operator=(const Terminal&) = delete;

  // Waits for one key; Timeout after `timeout`.
  Result<Key> read_key(std::chrono::milliseconds timeout);
  // Rewrites the status line on stderr.
  void status(const std::string& line);

 private:
  explicit Terminal(int fd, const termios& saved) : fd_(fd), saved_(saved) {}
  int fd_;
  termios saved_;
};

class InteractiveAligner final : public FrontCrossAligner {
 public:
  using KeySource = std::function<Result<Key>()>;
  using StatusSink = std::function<void(const std::string&)>;
  InteractiveAligner(KeySource keys, StatusSink status) : keys_(std::move(keys)), status_(std::move(status)) {}
  explicit InteractiveAligner(Terminal& terminal);

  std::string method() const override { return "cross_marks_interactive"; }
  Result<AlignResult> align(AxisCalibrationRun& run, const AlignRequest& request) override;

  double fine_step_px = 0.05;
  double coarse_step_px = 1.0;
  bool measure_each_move = true;  // show the camera's view of the separation after each key
  std::chrono::seconds key_timeout{600};

 private:
  KeySource keys_;
  StatusSink status_;
};

}  // namespace fro::calib
