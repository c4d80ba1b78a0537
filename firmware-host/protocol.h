// The rig microcontroller's USB protocol (docs/protocol.md): the frame codec and the messages.
//
// A frame is little-endian:  A5 5A | version u8 | type u8 | seq u16 | length u16 | payload | crc u16
// with CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final xor) over every byte
// from `version` to the end of the payload. Angles travel as int32 millidegrees (0.001 deg).
//
// Nothing here throws or reads out of bounds: every decoder takes a span, checks each length
// before it reads, and returns a Result naming what was wrong (fuzzed: fuzz/usb_frame_fuzz.cpp).
#pragma once

#include <cstddef>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <variant>
#include <vector>

#include "core/status.h"

namespace fro::firmware {

inline constexpr uint8_t kSync0 = 0xA5;
inline constexpr uint8_t kSync1 = 0x5A;
inline constexpr uint8_t kFrameVersion = 1;  // the framing itself; HELLO negotiates the protocol
inline constexpr size_t kHeaderSize = 8;
inline constexpr size_t kCrcSize = 2;
inline constexpr size_t kMaxPayload = 240;
inline constexpr size_t kMaxFrameSize = kHeaderSize + kMaxPayload + kCrcSize;  // 250: one bulk transfer
inline constexpr uint8_t kProtocolVersionMin = 1;
inline constexpr uint8_t kProtocolVersionMax = 1;
inline constexpr size_t kMaxSerialLength = 32;
inline constexpr size_t kMaxNackMessage = 200;

// Requests 0x01..0x3f (host to device); the reply to request T is T | 0x80 with the request's seq,
// or NACK. Events 0x40..0x7f (device to host) carry the device's own event counter in `seq`.
enum class MessageType : uint8_t {
  kHello = 0x01,
  kIdentify = 0x02,
  kHome = 0x03,
  kMoveAbsolute = 0x04,
  kMoveRelative = 0x05,
  kStop = 0x06,
  kGetStatus = 0x07,
  kSetBrightness = 0x08,
  kFrameSync = 0x09,

  kEventMoveComplete = 0x41,
  kEventLimitHit = 0x42,
  kEventFault = 0x43,

  kHelloReply = 0x81,
  kIdentifyReply = 0x82,
  kHomeReply = 0x83,
  kMoveAbsoluteReply = 0x84,
  kMoveRelativeReply = 0x85,
  kStopReply = 0x86,
  kStatusReply = 0x87,
  kSetBrightnessReply = 0x88,
  kFrameSyncReply = 0x89,
  kNack = 0xff,
};

// "MOVE_ABS", "STATUS_REPLY", or "0x3c" for a byte that names no type.
std::string message_type_name(MessageType type);
bool is_request(MessageType type);
bool is_event(MessageType type);
// The reply type a request expects (kHello -> kHelloReply).
MessageType reply_type(MessageType request);

uint16_t crc16_ccitt(std::span<const uint8_t> bytes);

struct Frame {
  MessageType type = MessageType::kNack;
  uint16_t seq = 0;
  std::vector<uint8_t> payload;
  bool operator==(const Frame&) const = default;
};

// Frame bytes, ready for one bulk transfer. The payload must hold at most kMaxPayload bytes
// (every message encoder below guarantees it).
std::vector<uint8_t> encode_frame(const Frame& frame);

struct DecodedFrame {
  Frame frame;
  size_t consumed = 0;  // bytes of `bytes` the frame took
};

// Decodes the one frame that starts at bytes[0]. Errors (all kParse): truncated, bad sync, unknown
// frame version, length over kMaxPayload, CRC mismatch; each message says which and the values.
Result<DecodedFrame> decode_frame(std::span<const uint8_t> bytes);

// Splits a byte stream (bulk transfers may split or join frames) into frames. Garbage and corrupt
// frames are skipped one byte at a time, so a good frame after a bad one is still found; the
// buffer never holds more than one frame's worth of undecided bytes plus the last push.
class FrameReader {
 public:
  struct Stats {
    uint64_t frames = 0;
    uint64_t crc_errors = 0;
    uint64_t header_errors = 0;  // bad version or length
    uint64_t skipped_bytes = 0;
  };

  void push(std::span<const uint8_t> bytes);
  // The next complete frame, or nullopt until more bytes arrive.
  std::optional<Frame> next();
  const Stats& stats() const { return stats_; }
  // Why the most recent bytes were skipped (Ok when nothing was).
  const Status& last_error() const { return last_error_; }
  size_t buffered() const { return buffer_.size(); }
  void clear() { buffer_.clear(); }

 private:
  std::vector<uint8_t> buffer_;
  Stats stats_;
  Status last_error_;
};

// ---- Messages -----------------------------------------------------------------------------------

// Millidegrees: the protocol's angle unit. Refuses NaN, infinity and values beyond int32.
Result<int32_t> degrees_to_millidegrees(double degrees, std::string_view what);
inline double millidegrees_to_degrees(int32_t mdeg) { return mdeg / 1000.0; }

// Stage status flags (StatusReply::flags).
enum StatusFlag : uint16_t {
  kFlagMoving = 1u << 0,
  kFlagHomed = 1u << 1,
  kFlagHardLimitMin = 1u << 2,  // the limit switch is pressed
  kFlagHardLimitMax = 1u << 3,
  kFlagSoftLimitMin = 1u << 4,  // at or beyond the soft limit
  kFlagSoftLimitMax = 1u << 5,
  kFlagHoming = 1u << 6,
};

// Fault bits (StatusReply::faults, FaultEvent::faults). Cleared by the next HOME.
enum FaultBit : uint32_t {
  kFaultStall = 1u << 0,      // the motor stalled; the position is lost (homed is cleared)
  kFaultHardLimit = 1u << 1,  // a move ran into a limit switch
  kFaultDriver = 1u << 2,     // the motor driver reported an error
};

// Capability bits (Identity::capabilities).
enum Capability : uint32_t {
  kCapStage = 1u << 0,
  kCapHoming = 1u << 1,
  kCapPanelBrightness = 1u << 2,
  kCapFrameSync = 1u << 3,
};

enum class NackReason : uint8_t {
  kBadRequest = 1,        // payload malformed for its type
  kUnknownType = 2,
  kNotHomed = 3,          // an absolute move before HOME
  kOutOfLimits = 4,       // target beyond the soft limits
  kBusy = 5,              // a move or homing is under way
  kFault = 6,             // a fault is latched; HOME clears it
  kUnsupported = 7,       // e.g. a layer the device does not have
  kVersionMismatch = 8,
  kNoSession = 9,         // a request before HELLO
};
std::string_view nack_reason_name(NackReason reason);

enum class MoveOutcome : uint8_t {
  kReached = 0,
  kStopped = 1,  // STOP, or the host went away
  kHomed = 2,
};
std::string_view move_outcome_name(MoveOutcome outcome);

struct Hello {
  static constexpr MessageType kType = MessageType::kHello;
  uint8_t min_version = kProtocolVersionMin;
  uint8_t max_version = kProtocolVersionMax;
  uint32_t session_id = 0;  // a new id starts a new dedup window on the device
  bool operator==(const Hello&) const = default;
};
struct IdentifyRequest {
  static constexpr MessageType kType = MessageType::kIdentify;
  bool operator==(const IdentifyRequest&) const = default;
};
struct HomeRequest {
  static constexpr MessageType kType = MessageType::kHome;
  bool operator==(const HomeRequest&) const = default;
};
struct MoveAbsolute {
  static constexpr MessageType kType = MessageType::kMoveAbsolute;
  int32_t target_mdeg = 0;
  bool operator==(const MoveAbsolute&) const = default;
};
struct MoveRelative {
  static constexpr MessageType kType = MessageType::kMoveRelative;
  int32_t delta_mdeg = 0;
  bool operator==(const MoveRelative&) const = default;
};
struct StopRequest {
  static constexpr MessageType kType = MessageType::kStop;
  bool operator==(const StopRequest&) const = default;
};
struct StatusRequest {
  static constexpr MessageType kType = MessageType::kGetStatus;
  bool operator==(const StatusRequest&) const = default;
};
struct SetBrightness {
  static constexpr MessageType kType = MessageType::kSetBrightness;
  uint8_t layer = 0;
  uint16_t permille = 0;  // 0..1000 of the panel's maximum
  bool operator==(const SetBrightness&) const = default;
};
struct FrameSync {
  static constexpr MessageType kType = MessageType::kFrameSync;
  uint32_t frame_id = 0;
  uint16_t pulse_us = 100;  // width of the trigger pulse on the sync line
  bool operator==(const FrameSync&) const = default;
};

struct HelloReply {
  static constexpr MessageType kType = MessageType::kHelloReply;
  uint8_t version = 0;  // the version both sides speak from now on
  uint8_t device_min = 0, device_max = 0;
  bool operator==(const HelloReply&) const = default;
};
struct Identity {
  static constexpr MessageType kType = MessageType::kIdentifyReply;
  uint8_t fw_major = 0, fw_minor = 0, fw_patch = 0;
  uint32_t capabilities = 0;
  int32_t soft_min_mdeg = 0, soft_max_mdeg = 0;
  uint32_t max_speed_mdeg_s = 0, accel_mdeg_s2 = 0;
  uint8_t layer_count = 0;
  std::string serial;  // at most kMaxSerialLength bytes
  bool operator==(const Identity&) const = default;
};
// HOME_REPLY, MOVE_ABS_REPLY and MOVE_REL_REPLY: the move was accepted and started.
struct MoveAccepted {
  MessageType type = MessageType::kMoveAbsoluteReply;
  uint32_t move_id = 0;
  int32_t target_mdeg = 0;
  bool operator==(const MoveAccepted&) const = default;
};
struct StopReply {
  static constexpr MessageType kType = MessageType::kStopReply;
  uint32_t move_id = 0;  // the move that was stopped, 0 when none ran
  bool operator==(const StopReply&) const = default;
};
struct StatusReply {
  static constexpr MessageType kType = MessageType::kStatusReply;
  int32_t position_mdeg = 0;
  int32_t target_mdeg = 0;
  uint16_t flags = 0;   // StatusFlag
  uint32_t faults = 0;  // FaultBit
  uint32_t move_id = 0;  // the latest move or homing, 0 before any
  bool operator==(const StatusReply&) const = default;
};
struct BrightnessReply {
  static constexpr MessageType kType = MessageType::kSetBrightnessReply;
  uint8_t layer = 0;
  uint16_t permille = 0;
  bool operator==(const BrightnessReply&) const = default;
};
struct FrameSyncReply {
  static constexpr MessageType kType = MessageType::kFrameSyncReply;
  uint32_t frame_id = 0;
  uint64_t device_time_us = 0;  // the device clock when the pulse went out
  bool operator==(const FrameSyncReply&) const = default;
};
struct Nack {
  static constexpr MessageType kType = MessageType::kNack;
  MessageType request = MessageType::kNack;
  NackReason reason = NackReason::kBadRequest;
  std::string message;  // at most kMaxNackMessage bytes
  bool operator==(const Nack&) const = default;
};

struct MoveComplete {
  static constexpr MessageType kType = MessageType::kEventMoveComplete;
  uint32_t move_id = 0;
  int32_t position_mdeg = 0;
  MoveOutcome outcome = MoveOutcome::kReached;
  bool operator==(const MoveComplete&) const = default;
};
struct LimitHit {
  static constexpr MessageType kType = MessageType::kEventLimitHit;
  uint32_t move_id = 0;
  int32_t position_mdeg = 0;
  uint8_t which = 0;  // kFlagHardLimitMin or kFlagHardLimitMax
  bool operator==(const LimitHit&) const = default;
};
struct FaultEvent {
  static constexpr MessageType kType = MessageType::kEventFault;
  uint32_t move_id = 0;
  int32_t position_mdeg = 0;
  uint32_t faults = 0;
  bool operator==(const FaultEvent&) const = default;
};

using Message = std::variant<Hello, IdentifyRequest, HomeRequest, MoveAbsolute, MoveRelative, StopRequest,
                             StatusRequest, SetBrightness, FrameSync, HelloReply, Identity, MoveAccepted,
                             StopReply, StatusReply, BrightnessReply, FrameSyncReply, Nack, MoveComplete,
                             LimitHit, FaultEvent>;

MessageType message_type(const Message& message);
// The frame for a message; strings longer than their limit are cut to it.
Frame encode_message(const Message& message, uint16_t seq);
// Decodes a frame's payload as its type says. Errors (kParse) name the type, the expected and the
// actual length, or the bad field value.
Result<Message> decode_message(const Frame& frame);

}  // namespace fro::firmware
