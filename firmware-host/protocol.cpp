#include "firmware-host/protocol.h"

#include <cmath>
#include <cstdio>
#include <limits>

namespace fro::firmware {
namespace {

std::string hex_byte(unsigned value) {
  char text[8];
  std::snprintf(text, sizeof text, "0x%02x", value & 0xffu);
  return text;
}

// Little-endian writer into a payload.
class ByteWriter {
 public:
  void u8(uint8_t v) { bytes_.push_back(v); }
  void u16(uint16_t v) {
    u8(static_cast<uint8_t>(v));
    u8(static_cast<uint8_t>(v >> 8));
  }
  void u32(uint32_t v) {
    u16(static_cast<uint16_t>(v));
    u16(static_cast<uint16_t>(v >> 16));
  }
  void u64(uint64_t v) {
    u32(static_cast<uint32_t>(v));
    u32(static_cast<uint32_t>(v >> 32));
  }
  void i32(int32_t v) { u32(static_cast<uint32_t>(v)); }
  // One length byte, then at most `max` bytes of text.
  void short_string(const std::string& s, size_t max) {
    const size_t n = std::min(s.size(), max);
    u8(static_cast<uint8_t>(n));
    bytes_.insert(bytes_.end(), s.begin(), s.begin() + static_cast<std::ptrdiff_t>(n));
  }
  std::vector<uint8_t> take() { return std::move(bytes_); }

 private:
  std::vector<uint8_t> bytes_;
};

// Bounds-checked little-endian reader: a read past the end sets the error and returns 0, so a
// decoder reads its fields straight through and checks once at the end.
class ByteReader {
 public:
  explicit ByteReader(std::span<const uint8_t> bytes) : bytes_(bytes) {}
  uint8_t u8() {
    if (!have(1)) return 0;
    return bytes_[pos_++];
  }
  uint16_t u16() {
    const uint16_t lo = u8();
    return static_cast<uint16_t>(lo | (static_cast<uint16_t>(u8()) << 8));
  }
  uint32_t u32() {
    const uint32_t lo = u16();
    return lo | (static_cast<uint32_t>(u16()) << 16);
  }
  uint64_t u64() {
    const uint64_t lo = u32();
    return lo | (static_cast<uint64_t>(u32()) << 32);
  }
  int32_t i32() { return static_cast<int32_t>(u32()); }
  std::string short_string(size_t max) {
    const size_t n = u8();
    if (n > max) {
      overrun_ = true;
      too_long_ = n;
      return {};
    }
    if (!have(n)) return {};
    std::string s(reinterpret_cast<const char*>(bytes_.data() + pos_), n);
    pos_ += n;
    return s;
  }
  bool overrun() const { return overrun_; }
  size_t remaining() const { return bytes_.size() - pos_; }
  size_t string_too_long() const { return too_long_; }

 private:
  bool have(size_t n) {
    if (overrun_ || bytes_.size() - pos_ < n) {
      overrun_ = true;
      return false;
    }
    return true;
  }
  std::span<const uint8_t> bytes_;
  size_t pos_ = 0;
  bool overrun_ = false;
  size_t too_long_ = 0;
};

struct TypeName {
  MessageType type;
  const char* name;
};
constexpr TypeName kTypeNames[] = {
    {MessageType::kHello, "HELLO"},
    {MessageType::kIdentify, "IDENTIFY"},
    {MessageType::kHome, "HOME"},
    {MessageType::kMoveAbsolute, "MOVE_ABS"},
    {MessageType::kMoveRelative, "MOVE_REL"},
    {MessageType::kStop, "STOP"},
    {MessageType::kGetStatus, "GET_STATUS"},
    {MessageType::kSetBrightness, "SET_BRIGHTNESS"},
    {MessageType::kFrameSync, "FRAME_SYNC"},
    {MessageType::kEventMoveComplete, "EVT_MOVE_COMPLETE"},
    {MessageType::kEventLimitHit, "EVT_LIMIT_HIT"},
    {MessageType::kEventFault, "EVT_FAULT"},
    {MessageType::kHelloReply, "HELLO_REPLY"},
    {MessageType::kIdentifyReply, "IDENTIFY_REPLY"},
    {MessageType::kHomeReply, "HOME_REPLY"},
    {MessageType::kMoveAbsoluteReply, "MOVE_ABS_REPLY"},
    {MessageType::kMoveRelativeReply, "MOVE_REL_REPLY"},
    {MessageType::kStopReply, "STOP_REPLY"},
    {MessageType::kStatusReply, "STATUS_REPLY"},
    {MessageType::kSetBrightnessReply, "SET_BRIGHTNESS_REPLY"},
    {MessageType::kFrameSyncReply, "FRAME_SYNC_REPLY"},
    {MessageType::kNack, "NACK"},
};

// What scan() found at the start of a buffer. The message is formatted only when asked for:
// the stream reader scans once per skipped garbage byte.
enum class ScanKind { kFrame, kNeedMore, kBad };
enum class ScanReason { kNone, kSync0, kSync1, kVersion, kShortHeader, kLength, kShortFrame, kCrc };
struct Scan {
  ScanKind kind = ScanKind::kNeedMore;
  ScanReason reason = ScanReason::kNone;
  size_t frame_size = 0;  // kFrame; the expected size for kShortFrame
  size_t have = 0;        // bytes available
  unsigned value = 0;     // the offending byte, version or length
  uint16_t sent_crc = 0, computed_crc = 0;
};

Status scan_error(const Scan& s) {
  char text[128];
  switch (s.reason) {
    case ScanReason::kNone: return Status::Ok();
    case ScanReason::kSync0: return ParseError("frame: bad sync byte " + hex_byte(s.value) + " at offset 0 (expected 0xa5)");
    case ScanReason::kSync1: return ParseError("frame: bad sync byte " + hex_byte(s.value) + " at offset 1 (expected 0x5a)");
    case ScanReason::kVersion:
      return ParseError("frame: unsupported frame version " + std::to_string(s.value) + " (this host speaks " +
                        std::to_string(kFrameVersion) + ")");
    case ScanReason::kShortHeader:
      return ParseError("frame: truncated: " + std::to_string(s.have) + " bytes, a header takes " + std::to_string(kHeaderSize));
    case ScanReason::kLength:
      return ParseError("frame: payload length " + std::to_string(s.value) + " over the limit of " + std::to_string(kMaxPayload));
    case ScanReason::kShortFrame:
      return ParseError("frame: truncated: " + std::to_string(s.have) + " bytes of a " + std::to_string(s.frame_size) + "-byte frame");
    case ScanReason::kCrc:
      std::snprintf(text, sizeof text, "frame: CRC mismatch: frame says 0x%04x, bytes give 0x%04x", s.sent_crc, s.computed_crc);
      return ParseError(text);
  }
  return InternalError("frame: unknown scan result");
}

Scan scan(std::span<const uint8_t> b) {
  Scan s;
  s.have = b.size();
  auto bad = [&s](ScanReason reason, unsigned value) {
    s.kind = ScanKind::kBad;
    s.reason = reason;
    s.value = value;
    return s;
  };
  if (b.size() >= 1 && b[0] != kSync0) return bad(ScanReason::kSync0, b[0]);
  if (b.size() >= 2 && b[1] != kSync1) return bad(ScanReason::kSync1, b[1]);
  if (b.size() >= 3 && b[2] != kFrameVersion) return bad(ScanReason::kVersion, b[2]);
  if (b.size() < kHeaderSize) {
    s.reason = ScanReason::kShortHeader;
    return s;
  }
  const size_t length = b[6] | (static_cast<size_t>(b[7]) << 8);
  if (length > kMaxPayload) return bad(ScanReason::kLength, static_cast<unsigned>(length));
  const size_t total = kHeaderSize + length + kCrcSize;
  if (b.size() < total) {
    s.reason = ScanReason::kShortFrame;
    s.frame_size = total;
    return s;
  }
  s.sent_crc = static_cast<uint16_t>(b[total - 2] | (b[total - 1] << 8));
  s.computed_crc = crc16_ccitt(b.subspan(2, total - 2 - kCrcSize));
  if (s.sent_crc != s.computed_crc) return bad(ScanReason::kCrc, 0);
  s.kind = ScanKind::kFrame;
  s.frame_size = total;
  return s;
}

Frame frame_from(std::span<const uint8_t> b, size_t total) {
  Frame f;
  f.type = static_cast<MessageType>(b[3]);
  f.seq = static_cast<uint16_t>(b[4] | (b[5] << 8));
  f.payload.assign(b.begin() + kHeaderSize, b.begin() + static_cast<std::ptrdiff_t>(total - kCrcSize));
  return f;
}

Status length_error(MessageType type, size_t expected, size_t got) {
  return ParseError(message_type_name(type) + ": payload of " + std::to_string(got) + " bytes, expected " +
                    std::to_string(expected));
}

}  // namespace

std::string message_type_name(MessageType type) {
  for (const auto& t : kTypeNames)
    if (t.type == type) return t.name;
  return hex_byte(static_cast<uint8_t>(type));
}

bool is_request(MessageType type) {
  const auto v = static_cast<uint8_t>(type);
  return v >= 0x01 && v <= 0x3f;
}
bool is_event(MessageType type) {
  const auto v = static_cast<uint8_t>(type);
  return v >= 0x40 && v <= 0x7f;
}
MessageType reply_type(MessageType request) {
  return static_cast<MessageType>(static_cast<uint8_t>(request) | 0x80u);
}

uint16_t crc16_ccitt(std::span<const uint8_t> bytes) {
  uint16_t crc = 0xffff;
  for (uint8_t byte : bytes) {
    crc ^= static_cast<uint16_t>(byte) << 8;
    for (int bit = 0; bit < 8; ++bit)
      crc = static_cast<uint16_t>((crc & 0x8000) ? (crc << 1) ^ 0x1021 : crc << 1);
  }
  return crc;
}

std::vector<uint8_t> encode_frame(const Frame& frame) {
  assert(frame.payload.size() <= kMaxPayload && "message encoders keep payloads within kMaxPayload");
  const size_t n = std::min(frame.payload.size(), kMaxPayload);
  std::vector<uint8_t> out;
  out.reserve(kHeaderSize + n + kCrcSize);
  out.push_back(kSync0);
  out.push_back(kSync1);
  out.push_back(kFrameVersion);
  out.push_back(static_cast<uint8_t>(frame.type));
  out.push_back(static_cast<uint8_t>(frame.seq));
  out.push_back(static_cast<uint8_t>(frame.seq >> 8));
  out.push_back(static_cast<uint8_t>(n));
  out.push_back(static_cast<uint8_t>(n >> 8));
  out.insert(out.end(), frame.payload.begin(), frame.payload.begin() + static_cast<std::ptrdiff_t>(n));
  const uint16_t crc = crc16_ccitt(std::span<const uint8_t>(out).subspan(2));
  out.push_back(static_cast<uint8_t>(crc));
  out.push_back(static_cast<uint8_t>(crc >> 8));
  return out;
}

Result<DecodedFrame> decode_frame(std::span<const uint8_t> bytes) {
  if (bytes.empty()) return ParseError("frame: empty input");
  Scan s = scan(bytes);
  if (s.kind != ScanKind::kFrame) return scan_error(s);
  return DecodedFrame{frame_from(bytes, s.frame_size), s.frame_size};
}

void FrameReader::push(std::span<const uint8_t> bytes) { buffer_.insert(buffer_.end(), bytes.begin(), bytes.end()); }

std::optional<Frame> FrameReader::next() {
  size_t start = 0;
  std::optional<Frame> found;
  std::optional<Scan> last_bad;  // formatted once, below, not once per skipped byte
  while (start < buffer_.size()) {
    const auto view = std::span<const uint8_t>(buffer_).subspan(start);
    Scan s = scan(view);
    if (s.kind == ScanKind::kNeedMore) break;
    if (s.kind == ScanKind::kFrame) {
      found = frame_from(view, s.frame_size);
      start += s.frame_size;
      ++stats_.frames;
      break;
    }
    // A bad byte at the front: drop it and look for the next sync. Errors are counted once per
    // frame-shaped failure (CRC, header); plain garbage bytes only add to skipped_bytes.
    if (s.reason == ScanReason::kCrc) {
      ++stats_.crc_errors;
    } else if (s.reason == ScanReason::kVersion || s.reason == ScanReason::kLength) {
      ++stats_.header_errors;
    }
    last_bad = s;
    ++stats_.skipped_bytes;
    ++start;
  }
  buffer_.erase(buffer_.begin(), buffer_.begin() + static_cast<std::ptrdiff_t>(start));
  if (last_bad) last_error_ = scan_error(*last_bad);
  return found;
}

Result<int32_t> degrees_to_millidegrees(double degrees, std::string_view what) {
  if (!std::isfinite(degrees)) return InvalidArgument(std::string(what) + " must be finite, got " + std::to_string(degrees));
  const double mdeg = std::round(degrees * 1000.0);
  if (mdeg < std::numeric_limits<int32_t>::min() || mdeg > std::numeric_limits<int32_t>::max())
    return OutOfRange(std::string(what) + " = " + std::to_string(degrees) + " deg does not fit int32 millidegrees");
  return static_cast<int32_t>(mdeg);
}

std::string_view nack_reason_name(NackReason reason) {
  switch (reason) {
    case NackReason::kBadRequest: return "bad_request";
    case NackReason::kUnknownType: return "unknown_type";
    case NackReason::kNotHomed: return "not_homed";
    case NackReason::kOutOfLimits: return "out_of_limits";
    case NackReason::kBusy: return "busy";
    case NackReason::kFault: return "fault";
    case NackReason::kUnsupported: return "unsupported";
    case NackReason::kVersionMismatch: return "version_mismatch";
    case NackReason::kNoSession: return "no_session";
  }
  return "unknown_reason";
}

std::string_view move_outcome_name(MoveOutcome outcome) {
  switch (outcome) {
    case MoveOutcome::kReached: return "reached";
    case MoveOutcome::kStopped: return "stopped";
    case MoveOutcome::kHomed: return "homed";
  }
  return "unknown";
}

MessageType message_type(const Message& message) {
  return std::visit(
      [](const auto& m) -> MessageType {
        using T = std::decay_t<decltype(m)>;
        if constexpr (std::is_same_v<T, MoveAccepted>) {
          return m.type;
        } else {
          return T::kType;
        }
      },
      message);
}

Frame encode_message(const Message& message, uint16_t seq) {
  ByteWriter w;
  std::visit(
      [&w](const auto& m) {
        using T = std::decay_t<decltype(m)>;
        if constexpr (std::is_same_v<T, Hello>) {
          w.u8(m.min_version);
          w.u8(m.max_version);
          w.u32(m.session_id);
        } else if constexpr (std::is_same_v<T, MoveAbsolute>) {
          w.i32(m.target_mdeg);
        } else if constexpr (std::is_same_v<T, MoveRelative>) {
          w.i32(m.delta_mdeg);
        } else if constexpr (std::is_same_v<T, SetBrightness> || std::is_same_v<T, BrightnessReply>) {
          w.u8(m.layer);
          w.u16(m.permille);
        } else if constexpr (std::is_same_v<T, FrameSync>) {
          w.u32(m.frame_id);
          w.u16(m.pulse_us);
        } else if constexpr (std::is_same_v<T, HelloReply>) {
          w.u8(m.version);
          w.u8(m.device_min);
          w.u8(m.device_max);
        } else if constexpr (std::is_same_v<T, Identity>) {
          w.u8(m.fw_major);
          w.u8(m.fw_minor);
          w.u8(m.fw_patch);
          w.u32(m.capabilities);
          w.i32(m.soft_min_mdeg);
          w.i32(m.soft_max_mdeg);
          w.u32(m.max_speed_mdeg_s);
          w.u32(m.accel_mdeg_s2);
          w.u8(m.layer_count);
          w.short_string(m.serial, kMaxSerialLength);
        } else if constexpr (std::is_same_v<T, MoveAccepted>) {
          w.u32(m.move_id);
          w.i32(m.target_mdeg);
        } else if constexpr (std::is_same_v<T, StopReply>) {
          w.u32(m.move_id);
        } else if constexpr (std::is_same_v<T, StatusReply>) {
          w.i32(m.position_mdeg);
          w.i32(m.target_mdeg);
          w.u16(m.flags);
          w.u32(m.faults);
          w.u32(m.move_id);
        } else if constexpr (std::is_same_v<T, FrameSyncReply>) {
          w.u32(m.frame_id);
          w.u64(m.device_time_us);
        } else if constexpr (std::is_same_v<T, Nack>) {
          w.u8(static_cast<uint8_t>(m.request));
          w.u8(static_cast<uint8_t>(m.reason));
          w.short_string(m.message, kMaxNackMessage);
        } else if constexpr (std::is_same_v<T, MoveComplete>) {
          w.u32(m.move_id);
          w.i32(m.position_mdeg);
          w.u8(static_cast<uint8_t>(m.outcome));
        } else if constexpr (std::is_same_v<T, LimitHit>) {
          w.u32(m.move_id);
          w.i32(m.position_mdeg);
          w.u8(m.which);
        } else if constexpr (std::is_same_v<T, FaultEvent>) {
          w.u32(m.move_id);
          w.i32(m.position_mdeg);
          w.u32(m.faults);
        }
        // IdentifyRequest, HomeRequest, StopRequest, StatusRequest: empty payloads.
      },
      message);
  return Frame{message_type(message), seq, w.take()};
}

Result<Message> decode_message(const Frame& frame) {
  const std::span<const uint8_t> p(frame.payload);
  ByteReader r(p);
  const MessageType type = frame.type;
  const std::string name = message_type_name(type);
  auto fixed = [&](size_t expected) -> Status {
    if (p.size() != expected) return length_error(type, expected, p.size());
    return Status::Ok();
  };
  // For messages ending in a string: the fixed part, then the string must end exactly at the end.
  auto finish_variable = [&]() -> Status {
    if (r.string_too_long() != 0)
      return ParseError(name + ": string of " + std::to_string(r.string_too_long()) + " bytes over its limit");
    if (r.overrun()) return ParseError(name + ": payload of " + std::to_string(p.size()) + " bytes ends inside a field");
    if (r.remaining() != 0) return ParseError(name + ": " + std::to_string(r.remaining()) + " bytes after the last field");
    return Status::Ok();
  };

  switch (type) {
    case MessageType::kHello: {
      FRO_RETURN_IF_ERROR(fixed(6));
      Hello m;
      m.min_version = r.u8();
      m.max_version = r.u8();
      m.session_id = r.u32();
      if (m.min_version > m.max_version)
        return ParseError("HELLO: min_version " + std::to_string(m.min_version) + " > max_version " +
                          std::to_string(m.max_version));
      return Message(m);
    }
    case MessageType::kIdentify: FRO_RETURN_IF_ERROR(fixed(0)); return Message(IdentifyRequest{});
    case MessageType::kHome: FRO_RETURN_IF_ERROR(fixed(0)); return Message(HomeRequest{});
    case MessageType::kStop: FRO_RETURN_IF_ERROR(fixed(0)); return Message(StopRequest{});
    case MessageType::kGetStatus: FRO_RETURN_IF_ERROR(fixed(0)); return Message(StatusRequest{});
    case MessageType::kMoveAbsolute: {
      FRO_RETURN_IF_ERROR(fixed(4));
      return Message(MoveAbsolute{r.i32()});
    }
    case MessageType::kMoveRelative: {
      FRO_RETURN_IF_ERROR(fixed(4));
      return Message(MoveRelative{r.i32()});
    }
    case MessageType::kSetBrightness:
    case MessageType::kSetBrightnessReply: {
      FRO_RETURN_IF_ERROR(fixed(3));
      const uint8_t layer = r.u8();
      const uint16_t permille = r.u16();
      if (permille > 1000) return ParseError(name + ": permille = " + std::to_string(permille) + ", must be <= 1000");
      if (type == MessageType::kSetBrightness) return Message(SetBrightness{layer, permille});
      return Message(BrightnessReply{layer, permille});
    }
    case MessageType::kFrameSync: {
      FRO_RETURN_IF_ERROR(fixed(6));
      FrameSync m;
      m.frame_id = r.u32();
      m.pulse_us = r.u16();
      return Message(m);
    }
    case MessageType::kHelloReply: {
      FRO_RETURN_IF_ERROR(fixed(3));
      HelloReply m;
      m.version = r.u8();
      m.device_min = r.u8();
      m.device_max = r.u8();
      return Message(m);
    }
    case MessageType::kIdentifyReply: {
      Identity m;
      m.fw_major = r.u8();
      m.fw_minor = r.u8();
      m.fw_patch = r.u8();
      m.capabilities = r.u32();
      m.soft_min_mdeg = r.i32();
      m.soft_max_mdeg = r.i32();
      m.max_speed_mdeg_s = r.u32();
      m.accel_mdeg_s2 = r.u32();
      m.layer_count = r.u8();
      m.serial = r.short_string(kMaxSerialLength);
      FRO_RETURN_IF_ERROR(finish_variable());
      if (m.soft_min_mdeg > m.soft_max_mdeg)
        return ParseError("IDENTIFY_REPLY: soft_min_mdeg " + std::to_string(m.soft_min_mdeg) + " > soft_max_mdeg " +
                          std::to_string(m.soft_max_mdeg));
      return Message(m);
    }
    case MessageType::kHomeReply:
    case MessageType::kMoveAbsoluteReply:
    case MessageType::kMoveRelativeReply: {
      FRO_RETURN_IF_ERROR(fixed(8));
      MoveAccepted m;
      m.type = type;
      m.move_id = r.u32();
      m.target_mdeg = r.i32();
      return Message(m);
    }
    case MessageType::kStopReply: {
      FRO_RETURN_IF_ERROR(fixed(4));
      return Message(StopReply{r.u32()});
    }
    case MessageType::kStatusReply: {
      FRO_RETURN_IF_ERROR(fixed(18));
      StatusReply m;
      m.position_mdeg = r.i32();
      m.target_mdeg = r.i32();
      m.flags = r.u16();
      m.faults = r.u32();
      m.move_id = r.u32();
      return Message(m);
    }
    case MessageType::kFrameSyncReply: {
      FRO_RETURN_IF_ERROR(fixed(12));
      FrameSyncReply m;
      m.frame_id = r.u32();
      m.device_time_us = r.u64();
      return Message(m);
    }
    case MessageType::kNack: {
      Nack m;
      const uint8_t request = r.u8();
      const uint8_t reason = r.u8();
      m.message = r.short_string(kMaxNackMessage);
      FRO_RETURN_IF_ERROR(finish_variable());
      if (!is_request(static_cast<MessageType>(request)) && request != 0)
        return ParseError("NACK: request type " + hex_byte(request) + " is not a request");
      if (reason < static_cast<uint8_t>(NackReason::kBadRequest) || reason > static_cast<uint8_t>(NackReason::kNoSession))
        return ParseError("NACK: unknown reason " + std::to_string(reason));
      m.request = static_cast<MessageType>(request);
      m.reason = static_cast<NackReason>(reason);
      return Message(m);
    }
    case MessageType::kEventMoveComplete: {
      FRO_RETURN_IF_ERROR(fixed(9));
      MoveComplete m;
      m.move_id = r.u32();
      m.position_mdeg = r.i32();
      const uint8_t outcome = r.u8();
      if (outcome > static_cast<uint8_t>(MoveOutcome::kHomed))
        return ParseError("EVT_MOVE_COMPLETE: unknown outcome " + std::to_string(outcome));
      m.outcome = static_cast<MoveOutcome>(outcome);
      return Message(m);
    }
    case MessageType::kEventLimitHit: {
      FRO_RETURN_IF_ERROR(fixed(9));
      LimitHit m;
      m.move_id = r.u32();
      m.position_mdeg = r.i32();
      m.which = r.u8();
      if (m.which != kFlagHardLimitMin && m.which != kFlagHardLimitMax)
        return ParseError("EVT_LIMIT_HIT: which = " + std::to_string(m.which) + " names no limit switch");
      return Message(m);
    }
    case MessageType::kEventFault: {
      FRO_RETURN_IF_ERROR(fixed(12));
      FaultEvent m;
      m.move_id = r.u32();
      m.position_mdeg = r.i32();
      m.faults = r.u32();
      return Message(m);
    }
  }
  return ParseError("frame: unknown message type " + hex_byte(static_cast<uint8_t>(type)));
}

}  // namespace fro::firmware
