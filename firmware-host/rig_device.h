// RigDevice: the host-side client of the rig microcontroller (docs/protocol.md), over a Transport.
//
// Every request gets a sequence number; a request that gets no answer is sent again with the same
// number, and the device answers a repeat from its cache without acting again, so a retried move
// never moves the stage twice. Soft limits (read from the device at open) are checked before a
// move is sent. When the device goes away, the next request reopens the transport, says HELLO
// again and re-reads identity and status. Waiting for a move uses the device's MOVE_COMPLETE /
// LIMIT_HIT / FAULT event, with a status poll as the fallback should an event be lost.
//
// Not thread-safe: one owner (the daemon's hardware thread, a command, a test) drives it.
#pragma once

#include <chrono>
#include <cstdint>
#include <deque>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/status.h"
#include "firmware-host/protocol.h"
#include "firmware-host/transport.h"

namespace fro::firmware {

struct RigDeviceOptions {
  std::chrono::milliseconds reply_timeout{250};  // per attempt
  int max_attempts = 3;                          // sends of one request, the first included
  std::chrono::milliseconds write_timeout{250};
  // How long the reconnect after an unplug keeps trying, and the pause between its tries.
  std::chrono::milliseconds reconnect_timeout{2000};
  std::chrono::milliseconds reconnect_interval{100};
  // While waiting for a move's event, the status is polled this often as a fallback.
  std::chrono::milliseconds poll_interval{500};
  // Waiting for a move gives up (and sends STOP) after this long.
  std::chrono::milliseconds move_timeout{60000};
  // 0 picks one at random; a fresh id tells the device a new client starts (new dedup window).
  uint32_t session_id = 0;
  // The clock deadlines are measured on, in ns. Empty means steady_clock; the sim gives its own so
  // that simulated time runs the deadlines in tests.
  std::function<int64_t()> clock_ns;
  // Sleeps `ns` of that clock between reconnect tries. Empty means std::this_thread::sleep_for.
  std::function<void(int64_t)> sleep_ns;
};
Status validate(const RigDeviceOptions& options);

struct DeviceIdentity {
  int protocol_version = 0;
  std::string firmware_version;  // "1.2.0"
  std::string serial;
  uint32_t capabilities = 0;     // Capability bits
  double soft_min_deg = 0, soft_max_deg = 0;
  double max_speed_deg_s = 0, accel_deg_s2 = 0;
  int layer_count = 0;
};

struct StageStatus {
  double position_deg = 0;
  double target_deg = 0;
  bool moving = false, homed = false, homing = false;
  bool hard_limit_min = false, hard_limit_max = false;
  bool soft_limit_min = false, soft_limit_max = false;
  uint32_t faults = 0;  // FaultBit
  uint32_t move_id = 0;
};
StageStatus stage_status_from(const StatusReply& reply);
// "stall,hard_limit"; "none" when zero.
std::string fault_names(uint32_t faults);

// How one move or homing ended. A move that was stopped is a result (outcome "stopped"); a limit
// hit, a stall or a fault is an error Status from the call instead.
struct MoveReport {
  uint32_t move_id = 0;
  double start_deg = 0;
  double target_deg = 0;
  double end_deg = 0;
  MoveOutcome outcome = MoveOutcome::kReached;
  double duration_s = 0;  // on the options' clock: simulated time with the sim
  int status_polls = 0;   // fallback polls made while waiting
};

struct RigDeviceStats {
  uint64_t requests = 0;
  uint64_t retries = 0;          // sends after the first
  uint64_t timeouts = 0;         // attempts that got no answer
  uint64_t stale_replies = 0;    // frames with the wrong seq or type, discarded
  uint64_t undecodable = 0;      // frames that framed but did not decode
  uint64_t events = 0;
  uint64_t event_gaps = 0;       // events the device counter says were lost
  uint64_t reconnects = 0;
  FrameReader::Stats frames;     // CRC and header errors, skipped bytes
};

class RigDevice {
 public:
  // Takes the transport, says HELLO, reads identity and status.
  static Result<std::unique_ptr<RigDevice>> open(std::unique_ptr<Transport> transport, RigDeviceOptions options = {});

  const DeviceIdentity& identity() const { return identity_; }
  // The status as last read (open, reconnect, each move's end).
  const StageStatus& last_status() const { return last_status_; }
  const RigDeviceStats& stats() const { return stats_; }
  std::string description() const { return transport_->description(); }

  Result<StageStatus> status();
  Result<DeviceIdentity> identify();

  // Each waits for the end of the motion (MoveReport) or fails: FailedPrecondition (not homed,
  // busy), OutOfRange (soft limits; nothing is sent), DeviceError (limit hit, stall, fault),
  // Timeout, Disconnected (with where the stage was found after reconnecting, if it could).
  Result<MoveReport> home();
  Result<MoveReport> move_to(double degrees);
  Result<MoveReport> move_by(double delta_degrees);

  // The same, split: start returns the accepted move; wait_for_move waits for its end.
  struct StartedMove {
    uint32_t move_id = 0;
    double start_deg = 0;
    double target_deg = 0;
    int64_t started_ns = 0;
  };
  Result<StartedMove> start_home();
  Result<StartedMove> start_move_to(double degrees);
  Result<StartedMove> start_move_by(double delta_degrees);
  Result<MoveReport> wait_for_move(const StartedMove& move);

  // Stops any motion (decelerating); returns the status after the stop was accepted.
  Result<StageStatus> stop();
  // `level` in [0, 1] of the panel's maximum, on layer 0 (near) or 1 (far).
  Status set_panel_brightness(int layer, double level);
  struct FrameSyncReport {
    uint32_t frame_id = 0;
    uint64_t device_time_us = 0;
  };
  Result<FrameSyncReport> frame_sync(uint32_t frame_id, int pulse_us = 100);

  // Reopens the transport and re-reads identity and status (done on its own after an unplug).
  Status reconnect();

 private:
  RigDevice(std::unique_ptr<Transport> transport, RigDeviceOptions options);
  Status handshake();
  // Sends one request and returns its decoded reply (a NACK becomes an error Status). Retries on
  // timeouts, reconnects once on Disconnected.
  Result<Message> transact(const Message& request);
  Result<Message> transact_once(const Frame& frame, bool* retryable);
  // Reads frames until `deadline_ns`, stashing events; returns the first frame for which `want`
  // is true. Timeout at the deadline.
  Result<Frame> read_until(int64_t deadline_ns, const std::function<bool(const Frame&)>& want);
  void stash_event(const Frame& frame);
  Result<StartedMove> start(const Message& request, double start_deg);
  Status check_soft_limits(double target_deg) const;
  int64_t now_ns() const;
  uint16_t next_seq();

  std::unique_ptr<Transport> transport_;
  RigDeviceOptions options_;
  FrameReader reader_;
  DeviceIdentity identity_;
  StageStatus last_status_;
  RigDeviceStats stats_;
  std::deque<Message> events_;  // events read while waiting for something else
  std::optional<uint16_t> last_event_seq_;
  uint16_t seq_ = 0;
  bool in_reconnect_ = false;
};

// Opens rig devices by URI: "usb:1209:0001" (libusb), "usb:1209:0001:SERIAL", "sim:" (sim/).
class DeviceRegistry {
 public:
  using Factory = std::function<Result<std::unique_ptr<RigDevice>>(const std::string& rest, const RigDeviceOptions&)>;
  void add(const std::string& scheme, Factory factory);
  Result<std::unique_ptr<RigDevice>> open(const std::string& uri, const RigDeviceOptions& options = {}) const;
  std::vector<std::string> schemes() const;

 private:
  std::map<std::string, Factory> factories_;
};

// Adds "usb" (firmware-host/usb/). sim/ adds "sim" with sim::add_firmware_backend.
void add_hardware_backends(DeviceRegistry& registry);

}  // namespace fro::firmware
