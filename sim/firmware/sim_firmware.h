// The simulated rig microcontroller: the device side of docs/protocol.md over a StageModel, with
// faults that tests inject. It speaks bytes, so the same object plays the device behind the
// in-memory transport ("sim:") and behind the umockdev-emulated USB bus (it is a BulkDeviceModel).
//
// Device behaviour the host relies on:
//  - a request whose (seq, type, payload) repeats the last few is answered from the reply cache
//    and not acted on again (so a retried move never moves twice); HELLO with a new session id
//    clears that cache;
//  - frames with a bad CRC or framing are dropped without an answer (the host times out, retries);
//  - when the host goes away (unplug) the stage decelerates to a stop; position and homing stay.
//
// Thread-safe: umockdev's thread, the host's thread and the sim camera (which reads the true
// angle) may call at once.
#pragma once

#include <chrono>
#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include "core/status.h"
#include "firmware-host/protocol.h"
#include "firmware-host/rig_device.h"
#include "firmware-host/usb/umockdev_device.h"
#include "sim/firmware/sim_clock.h"
#include "sim/firmware/stage_model.h"

namespace fro::sim {

struct SimFirmwareOptions {
  StageOptions stage;
  std::string serial = "FRO-SIM-0001";
  uint8_t fw_major = 1, fw_minor = 0, fw_patch = 0;
  int layer_count = 2;
  uint64_t seed = 1;  // corrupted-byte positions and the stage's power-up angle
  // Null: a ManualClock starting at 0.
  std::shared_ptr<SimClock> clock;
};
Status validate(const SimFirmwareOptions& options);

struct SimFirmwareStats {
  uint64_t frames_received = 0;
  uint64_t bad_frames_received = 0;  // CRC or framing errors, dropped
  uint64_t requests_executed = 0;    // acted on (not from the cache)
  uint64_t duplicates_answered = 0;  // answered from the reply cache
  uint64_t moves_started = 0;        // moves and homings that began
  uint64_t replies_sent = 0;
  uint64_t events_sent = 0;
  uint64_t replies_dropped = 0;      // by an injected fault
  uint64_t frames_corrupted = 0;     // by an injected fault
};

struct FrameSyncRecord {
  uint32_t frame_id = 0;
  uint16_t pulse_us = 0;
  int64_t at_ns = 0;
};

class SimFirmware final : public firmware::BulkDeviceModel {
 public:
  static Result<std::shared_ptr<SimFirmware>> create(SimFirmwareOptions options = {});

  // ---- the wire (BulkDeviceModel) ----
  void on_bulk_out(std::span<const uint8_t> bytes) override;
  std::vector<uint8_t> take_bulk_in(size_t max_bytes) override;
  bool plugged() const override;

  // Runs the device up to the clock's now: ends motions, queues their events.
  void poll();
  // The next time poll() has something to do (a motion's end, a replug); empty when idle.
  std::optional<int64_t> next_wakeup_ns() const;
  SimClock& clock() const { return *clock_; }

  // ---- truth, for the sim camera and for tests (the code under test never reads these) ----
  double true_mechanical_angle_deg() const;
  double reported_position_deg() const;
  bool homed() const;
  bool moving() const;
  double panel_brightness(int layer) const;  // [0, 1]; NaN for a layer that does not exist
  std::vector<FrameSyncRecord> frame_syncs() const;
  SimFirmwareStats stats() const;
  const SimFirmwareOptions& options() const { return options_; }

  // ---- faults ----
  // The cable comes out; with `replug_after`, it goes back in by itself after that much clock time.
  void unplug(std::optional<std::chrono::nanoseconds> replug_after = std::nullopt);
  void replug();
  // The next motion stalls after `fraction` of its duration (FAULT event, homed cleared).
  void inject_stall(double fraction = 0.5);
  // The reply faults below hit the next `n` replies, or with `only`, the next `n` replies to that
  // request type (so a test can aim at the MOVE and not the status read before it).
  // Acts on the requests, but their replies are lost.
  void drop_replies(int n, std::optional<firmware::MessageType> only = std::nullopt);
  // Neither acts nor answers while on (a hung firmware).
  void set_unresponsive(bool on);
  // Flips one (seeded) bit of each of the next `n` replies, CRC left as it was.
  void corrupt_replies(int n, std::optional<firmware::MessageType> only = std::nullopt);
  // Sends only the first half of each of the next `n` replies.
  void truncate_replies(int n, std::optional<firmware::MessageType> only = std::nullopt);
  // Sends the next `n` replies with seq + 1.
  void wrong_seq_replies(int n, std::optional<firmware::MessageType> only = std::nullopt);
  // Loses the next `n` events.
  void drop_events(int n);
  // Power cycle: forgets the session and the reply cache; the stage stops and is not homed.
  void reset();

 private:
  explicit SimFirmware(SimFirmwareOptions options);
  void handle_frame(const firmware::Frame& frame);
  firmware::Message execute(const firmware::Message& request, firmware::MessageType type);
  void send(const firmware::Frame& frame, bool is_reply);
  void emit_event(const firmware::Message& event);
  void poll_locked(int64_t now);
  bool plugged_locked(int64_t now) const;
  firmware::StatusReply status_locked(int64_t now) const;
  int32_t mdeg(double deg) const;

  SimFirmwareOptions options_;
  std::shared_ptr<SimClock> clock_;
  mutable std::mutex mutex_;
  StageModel stage_;
  firmware::FrameReader reader_;
  std::deque<std::vector<uint8_t>> out_;  // frames waiting for a bulk IN transfer
  std::mt19937_64 rng_;

  struct CachedReply {
    uint16_t seq = 0;
    firmware::MessageType type{};
    std::vector<uint8_t> payload;
    firmware::Frame reply;
  };
  std::deque<CachedReply> cache_;
  std::optional<uint32_t> session_;
  uint32_t move_id_ = 0;
  uint32_t faults_ = 0;
  uint16_t event_seq_ = 0;
  std::vector<double> brightness_;
  std::vector<FrameSyncRecord> syncs_;
  SimFirmwareStats stats_;

  bool unplugged_ = false;
  std::optional<int64_t> replug_at_ns_;
  bool unresponsive_ = false;
  struct ReplyFault {
    int count = 0;
    std::optional<firmware::MessageType> only;  // a request type
    // Consumes one use when it applies to a reply of `reply_type`.
    bool take(firmware::MessageType reply_type);
  };
  ReplyFault drop_, corrupt_, truncate_, wrong_seq_;
  int drop_events_ = 0;
};

// The in-memory transport to a SimFirmware: write hands bytes over, read waits on the firmware's
// clock (a ManualClock jumps, so tests run in simulated time).
class SimTransport final : public firmware::Transport {
 public:
  explicit SimTransport(std::shared_ptr<SimFirmware> firmware) : firmware_(std::move(firmware)) {}
  Status write(std::span<const uint8_t> bytes, std::chrono::milliseconds timeout) override;
  Result<std::vector<uint8_t>> read(std::chrono::milliseconds timeout) override;
  Status reopen() override;
  std::string description() const override { return "sim:"; }

 private:
  std::shared_ptr<SimFirmware> firmware_;
};

// RigDeviceOptions whose clock and sleeps are the firmware's (simulated time for a ManualClock).
firmware::RigDeviceOptions sim_device_options(const std::shared_ptr<SimFirmware>& firmware,
                                              firmware::RigDeviceOptions base = {});

// Registers "sim:" → a RigDevice on `firmware` through a SimTransport.
void add_firmware_backend(firmware::DeviceRegistry& registry, std::shared_ptr<SimFirmware> firmware);

}  // namespace fro::sim
