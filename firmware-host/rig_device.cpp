#include "firmware-host/rig_device.h"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <random>
#include <thread>

namespace fro::firmware {
namespace {

constexpr size_t kMaxStashedEvents = 64;

std::string deg_text(double deg) {
  char text[32];
  std::snprintf(text, sizeof text, "%.3f deg", deg);
  return text;
}

int64_t ms_to_ns(std::chrono::milliseconds ms) { return static_cast<int64_t>(ms.count()) * 1'000'000; }

Status status_from_nack(const Nack& nack, const std::string& device) {
  const std::string text = "device " + device + " refused " + message_type_name(nack.request) + ": " +
                           std::string(nack_reason_name(nack.reason)) + (nack.message.empty() ? "" : ": " + nack.message);
  switch (nack.reason) {
    case NackReason::kNotHomed:
    case NackReason::kBusy:
    case NackReason::kNoSession: return FailedPrecondition(text);
    case NackReason::kOutOfLimits: return OutOfRange(text);
    case NackReason::kFault: return DeviceError(text);
    case NackReason::kUnsupported:
    case NackReason::kUnknownType:
    case NackReason::kVersionMismatch: return Unsupported(text);
    case NackReason::kBadRequest: return InvalidArgument(text);
  }
  return ProtocolError(text);
}

uint32_t random_session_id() {
  std::random_device rd;
  uint32_t id = 0;
  while (id == 0) id = rd();
  return id;
}

}  // namespace

Status validate(const RigDeviceOptions& o) {
  auto positive = [](std::chrono::milliseconds v, const char* name) -> Status {
    if (v.count() <= 0) return InvalidArgument(std::string("RigDeviceOptions.") + name + " must be > 0 ms, got " + std::to_string(v.count()));
    return Status::Ok();
  };
  FRO_RETURN_IF_ERROR(positive(o.reply_timeout, "reply_timeout"));
  FRO_RETURN_IF_ERROR(positive(o.write_timeout, "write_timeout"));
  FRO_RETURN_IF_ERROR(positive(o.reconnect_timeout, "reconnect_timeout"));
  FRO_RETURN_IF_ERROR(positive(o.reconnect_interval, "reconnect_interval"));
  FRO_RETURN_IF_ERROR(positive(o.poll_interval, "poll_interval"));
  FRO_RETURN_IF_ERROR(positive(o.move_timeout, "move_timeout"));
  if (o.max_attempts < 1 || o.max_attempts > 20)
    return InvalidArgument("RigDeviceOptions.max_attempts must be in [1, 20], got " + std::to_string(o.max_attempts));
  return Status::Ok();
}

StageStatus stage_status_from(const StatusReply& r) {
  StageStatus s;
  s.position_deg = millidegrees_to_degrees(r.position_mdeg);
  s.target_deg = millidegrees_to_degrees(r.target_mdeg);
  s.moving = r.flags & kFlagMoving;
  s.homed = r.flags & kFlagHomed;
  s.homing = r.flags & kFlagHoming;
  s.hard_limit_min = r.flags & kFlagHardLimitMin;
  s.hard_limit_max = r.flags & kFlagHardLimitMax;
  s.soft_limit_min = r.flags & kFlagSoftLimitMin;
  s.soft_limit_max = r.flags & kFlagSoftLimitMax;
  s.faults = r.faults;
  s.move_id = r.move_id;
  return s;
}

std::string fault_names(uint32_t faults) {
  if (faults == 0) return "none";
  std::string out;
  auto add = [&](uint32_t bit, const char* name) {
    if (faults & bit) out += (out.empty() ? "" : ",") + std::string(name);
  };
  add(kFaultStall, "stall");
  add(kFaultHardLimit, "hard_limit");
  add(kFaultDriver, "driver");
  const uint32_t unknown = faults & ~(kFaultStall | kFaultHardLimit | kFaultDriver);
  if (unknown) out += (out.empty() ? "" : ",") + std::string("unknown_bits_") + std::to_string(unknown);
  return out;
}

RigDevice::RigDevice(std::unique_ptr<Transport> transport, RigDeviceOptions options)
    : transport_(std::move(transport)), options_(std::move(options)) {
  if (options_.session_id == 0) options_.session_id = random_session_id();
}

Result<std::unique_ptr<RigDevice>> RigDevice::open(std::unique_ptr<Transport> transport, RigDeviceOptions options) {
  if (!transport) return InvalidArgument("RigDevice::open: no transport");
  FRO_RETURN_IF_ERROR(validate(options));
  std::unique_ptr<RigDevice> device(new RigDevice(std::move(transport), std::move(options)));
  device->in_reconnect_ = true;  // a failing open reports its error; it does not try to reconnect
  Status hs = device->handshake();
  device->in_reconnect_ = false;
  if (!hs.ok()) return hs.with_context(device->description());
  return device;
}

int64_t RigDevice::now_ns() const {
  if (options_.clock_ns) return options_.clock_ns();
  return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

uint16_t RigDevice::next_seq() {
  ++seq_;
  if (seq_ == 0) ++seq_;  // 0 is never a request's number
  return seq_;
}

Status RigDevice::handshake() {
  Hello hello;
  hello.session_id = options_.session_id;
  FRO_ASSIGN_OR_RETURN(Message hello_reply, transact(hello));
  const auto& hr = std::get<HelloReply>(hello_reply);
  if (hr.version < kProtocolVersionMin || hr.version > kProtocolVersionMax)
    return Unsupported("device speaks protocol version " + std::to_string(hr.version) + " (supports " +
                       std::to_string(hr.device_min) + ".." + std::to_string(hr.device_max) + "), this host " +
                       std::to_string(kProtocolVersionMin) + ".." + std::to_string(kProtocolVersionMax));
  identity_.protocol_version = hr.version;
  FRO_ASSIGN_OR_RETURN(DeviceIdentity id, identify());
  (void)id;
  FRO_ASSIGN_OR_RETURN(StageStatus st, status());
  (void)st;
  return Status::Ok();
}

Result<DeviceIdentity> RigDevice::identify() {
  FRO_ASSIGN_OR_RETURN(Message reply, transact(IdentifyRequest{}));
  const auto& m = std::get<Identity>(reply);
  const int version = identity_.protocol_version;
  identity_ = DeviceIdentity{};
  identity_.protocol_version = version;
  identity_.firmware_version = std::to_string(m.fw_major) + "." + std::to_string(m.fw_minor) + "." + std::to_string(m.fw_patch);
  identity_.serial = m.serial;
  identity_.capabilities = m.capabilities;
  identity_.soft_min_deg = millidegrees_to_degrees(m.soft_min_mdeg);
  identity_.soft_max_deg = millidegrees_to_degrees(m.soft_max_mdeg);
  identity_.max_speed_deg_s = m.max_speed_mdeg_s / 1000.0;
  identity_.accel_deg_s2 = m.accel_mdeg_s2 / 1000.0;
  identity_.layer_count = m.layer_count;
  return identity_;
}

Result<StageStatus> RigDevice::status() {
  FRO_ASSIGN_OR_RETURN(Message reply, transact(StatusRequest{}));
  last_status_ = stage_status_from(std::get<StatusReply>(reply));
  return last_status_;
}

Result<Message> RigDevice::transact(const Message& request) {
  const MessageType type = message_type(request);
  const uint16_t seq = next_seq();
  const Frame frame = encode_message(request, seq);
  ++stats_.requests;
  bool reconnected = false;
  Status last = Status::Ok();
  int attempts = 0;
  while (attempts < options_.max_attempts) {
    if (attempts > 0) ++stats_.retries;
    ++attempts;
    bool retryable = false;
    Result<Message> reply = transact_once(frame, &retryable);
    if (reply.ok()) {
      if (const auto* nack = std::get_if<Nack>(&reply.value())) {
        if (nack->reason == NackReason::kNoSession && !in_reconnect_ && !reconnected) {
          // The device restarted and forgot us: say HELLO again, then send the request again.
          in_reconnect_ = true;
          Status hs = handshake();
          in_reconnect_ = false;
          FRO_RETURN_IF_ERROR(hs);
          reconnected = true;
          --attempts;
          continue;
        }
        return status_from_nack(*nack, description());
      }
      return reply;
    }
    last = reply.status();
    if (last.code() == ErrorCode::kDisconnected) {
      if (in_reconnect_ || reconnected)
        return Disconnected(description() + ": went away during " + message_type_name(type) + ": " + last.message());
      Status rc = reconnect();
      if (!rc.ok())
        return Disconnected(description() + ": went away during " + message_type_name(type) + " and did not come back: " +
                            rc.message());
      reconnected = true;
      --attempts;  // the send that met the unplug does not count; the same seq goes again
      continue;
    }
    if (!retryable) return last;
  }
  return Timeout("no answer to " + message_type_name(type) + " (seq " + std::to_string(seq) + ") from " + description() +
                 " after " + std::to_string(options_.max_attempts) + " attempts of " +
                 std::to_string(options_.reply_timeout.count()) + " ms (last: " + last.message() + ")");
}

Result<Message> RigDevice::transact_once(const Frame& frame, bool* retryable) {
  *retryable = false;
  const std::vector<uint8_t> bytes = encode_frame(frame);
  Status w = transport_->write(bytes, options_.write_timeout);
  if (!w.ok()) {
    if (w.code() == ErrorCode::kTimeout) {
      ++stats_.timeouts;
      *retryable = true;
    }
    return w;
  }
  const MessageType want_type = reply_type(frame.type);
  const uint16_t seq = frame.seq;
  const int64_t deadline = now_ns() + ms_to_ns(options_.reply_timeout);
  while (true) {
    Result<Frame> got = read_until(deadline, [&](const Frame& f) {
      return f.seq == seq && (f.type == want_type || f.type == MessageType::kNack);
    });
    if (!got.ok()) {
      if (got.status().code() == ErrorCode::kTimeout) {
        ++stats_.timeouts;
        *retryable = true;
      }
      return got.status();
    }
    Result<Message> decoded = decode_message(*got);
    if (!decoded.ok()) {
      // It framed with a good CRC yet does not decode: a firmware bug, not line noise. Retrying
      // gets the same bytes from the device's cache, so report it.
      ++stats_.undecodable;
      return ProtocolError(description() + ": reply to " + message_type_name(frame.type) + ": " + decoded.status().message());
    }
    if (const auto* nack = std::get_if<Nack>(&decoded.value()); nack && nack->request != frame.type) {
      ++stats_.stale_replies;  // a NACK for another request that reused this seq
      continue;
    }
    return decoded;
  }
}

Result<Frame> RigDevice::read_until(int64_t deadline_ns, const std::function<bool(const Frame&)>& want) {
  while (true) {
    while (std::optional<Frame> f = reader_.next()) {
      stats_.frames = reader_.stats();
      if (is_event(f->type)) {
        stash_event(*f);
        if (want(*f)) return *f;
        continue;
      }
      if (want(*f)) return *f;
      ++stats_.stale_replies;
    }
    stats_.frames = reader_.stats();
    const int64_t remaining = deadline_ns - now_ns();
    if (remaining <= 0) return Timeout(description() + ": nothing within the deadline");
    const auto wait = std::chrono::milliseconds((remaining + 999'999) / 1'000'000);
    Result<std::vector<uint8_t>> bytes = transport_->read(wait);
    if (!bytes.ok()) {
      if (bytes.status().code() == ErrorCode::kTimeout) continue;  // the loop checks the deadline
      return bytes.status();
    }
    reader_.push(*bytes);
  }
}

void RigDevice::stash_event(const Frame& frame) {
  ++stats_.events;
  if (last_event_seq_) {
    const uint16_t expected = static_cast<uint16_t>(*last_event_seq_ + 1);
    if (frame.seq != expected) stats_.event_gaps += static_cast<uint16_t>(frame.seq - expected);
  }
  last_event_seq_ = frame.seq;
  Result<Message> m = decode_message(frame);
  if (!m.ok()) {
    ++stats_.undecodable;
    return;
  }
  if (events_.size() >= kMaxStashedEvents) events_.pop_front();
  events_.push_back(std::move(m).value());
}

Status RigDevice::reconnect() {
  in_reconnect_ = true;
  ++stats_.reconnects;
  const int64_t deadline = now_ns() + ms_to_ns(options_.reconnect_timeout);
  Status last = Status::Ok();
  int tries = 0;
  while (true) {
    ++tries;
    last = transport_->reopen();
    if (last.ok()) {
      reader_.clear();
      last_event_seq_.reset();
      last = handshake();
      if (last.ok()) break;
    }
    if (now_ns() >= deadline) {
      in_reconnect_ = false;
      return Disconnected(description() + ": reconnect failed after " + std::to_string(tries) + " tries in " +
                          std::to_string(options_.reconnect_timeout.count()) + " ms: " + last.to_string());
    }
    if (options_.sleep_ns) {
      options_.sleep_ns(ms_to_ns(options_.reconnect_interval));
    } else {
      std::this_thread::sleep_for(options_.reconnect_interval);
    }
  }
  in_reconnect_ = false;
  return Status::Ok();
}

Status RigDevice::check_soft_limits(double target_deg) const {
  if (target_deg < identity_.soft_min_deg || target_deg > identity_.soft_max_deg)
    return OutOfRange("move target " + deg_text(target_deg) + " is beyond the soft limits [" + deg_text(identity_.soft_min_deg) +
                      ", " + deg_text(identity_.soft_max_deg) + "] of " + description() + "; nothing was sent");
  return Status::Ok();
}

Result<RigDevice::StartedMove> RigDevice::start(const Message& request, double start_deg) {
  FRO_ASSIGN_OR_RETURN(Message reply, transact(request));
  const auto& accepted = std::get<MoveAccepted>(reply);
  StartedMove move;
  move.move_id = accepted.move_id;
  move.start_deg = start_deg;
  move.target_deg = millidegrees_to_degrees(accepted.target_mdeg);
  move.started_ns = now_ns();
  return move;
}

Result<RigDevice::StartedMove> RigDevice::start_home() {
  FRO_ASSIGN_OR_RETURN(StageStatus st, status());
  return start(HomeRequest{}, st.position_deg);
}

Result<RigDevice::StartedMove> RigDevice::start_move_to(double degrees) {
  FRO_ASSIGN_OR_RETURN(int32_t target_mdeg, degrees_to_millidegrees(degrees, "move target"));
  FRO_ASSIGN_OR_RETURN(StageStatus st, status());
  if (!st.homed)
    return FailedPrecondition("move to " + deg_text(degrees) + ": the stage of " + description() +
                              " is not homed (home it first; relative moves work unhomed)");
  FRO_RETURN_IF_ERROR(check_soft_limits(millidegrees_to_degrees(target_mdeg)));
  return start(MoveAbsolute{target_mdeg}, st.position_deg);
}

Result<RigDevice::StartedMove> RigDevice::start_move_by(double delta_degrees) {
  FRO_ASSIGN_OR_RETURN(int32_t delta_mdeg, degrees_to_millidegrees(delta_degrees, "move delta"));
  FRO_ASSIGN_OR_RETURN(StageStatus st, status());
  // Unhomed, the position is only a count since power-up: soft limits mean nothing yet, and the
  // limit switches are what protects the stage.
  if (st.homed) FRO_RETURN_IF_ERROR(check_soft_limits(st.position_deg + millidegrees_to_degrees(delta_mdeg)));
  return start(MoveRelative{delta_mdeg}, st.position_deg);
}

Result<MoveReport> RigDevice::wait_for_move(const StartedMove& move) {
  const uint64_t reconnects_before = stats_.reconnects;
  const int64_t deadline = move.started_ns + ms_to_ns(options_.move_timeout);
  int64_t next_poll = now_ns() + ms_to_ns(options_.poll_interval);
  MoveReport report;
  report.move_id = move.move_id;
  report.start_deg = move.start_deg;
  report.target_deg = move.target_deg;
  const std::string what = "move " + std::to_string(move.move_id) + " to " + deg_text(move.target_deg);

  auto disconnected_report = [&]() -> Status {
    std::string found = "reconnected: the stage is at " + deg_text(last_status_.position_deg) +
                        (last_status_.moving ? ", still moving" : ", stopped") + (last_status_.homed ? ", homed" : ", not homed");
    return Disconnected(description() + " went away during " + what + "; " + found);
  };
  auto finish = [&](double end_deg, MoveOutcome outcome) -> Result<MoveReport> {
    report.end_deg = end_deg;
    report.outcome = outcome;
    report.duration_s = (now_ns() - move.started_ns) * 1e-9;
    return report;
  };

  while (true) {
    while (!events_.empty()) {
      Message ev = std::move(events_.front());
      events_.pop_front();
      if (const auto* done = std::get_if<MoveComplete>(&ev); done && done->move_id == move.move_id) {
        last_status_.moving = false;
        last_status_.position_deg = millidegrees_to_degrees(done->position_mdeg);
        if (done->outcome == MoveOutcome::kHomed) last_status_.homed = true;
        return finish(last_status_.position_deg, done->outcome);
      }
      if (const auto* hit = std::get_if<LimitHit>(&ev); hit && hit->move_id == move.move_id) {
        (void)status();
        return DeviceError(description() + ": " + what + " ran into the " +
                           (hit->which == kFlagHardLimitMin ? "minimum" : "maximum") + " limit switch at " +
                           deg_text(millidegrees_to_degrees(hit->position_mdeg)) + "; the stage stopped there");
      }
      if (const auto* fault = std::get_if<FaultEvent>(&ev); fault && fault->move_id == move.move_id) {
        (void)status();
        return DeviceError(description() + ": fault " + fault_names(fault->faults) + " during " + what + " at " +
                           deg_text(millidegrees_to_degrees(fault->position_mdeg)) +
                           ((fault->faults & kFaultStall) ? "; the position is lost: home again" : ""));
      }
      // Events of earlier moves: nothing waits for them any more.
    }
    const int64_t now = now_ns();
    if (now >= deadline) {
      (void)stop();
      return Timeout(description() + ": " + what + " did not finish within " + std::to_string(options_.move_timeout.count()) +
                     " ms; STOP sent; the stage is at " + deg_text(last_status_.position_deg));
    }
    Result<Frame> got = read_until(std::min(deadline, next_poll), [](const Frame& f) { return is_event(f.type); });
    if (got.ok()) continue;
    const ErrorCode code = got.status().code();
    if (code == ErrorCode::kDisconnected) {
      Status rc = reconnect();
      if (!rc.ok()) return Disconnected(description() + " went away during " + what + ": " + rc.message());
      return disconnected_report();
    }
    if (code != ErrorCode::kTimeout) return got.status();
    // No event in a poll interval: ask. This catches a lost event and a move that was replaced.
    ++report.status_polls;
    Result<StageStatus> st = status();
    if (stats_.reconnects != reconnects_before) return disconnected_report();
    if (!st.ok()) return st.status().with_context("waiting for " + what);
    next_poll = now_ns() + ms_to_ns(options_.poll_interval);
    if (st->move_id == move.move_id && !st->moving && events_.empty()) {
      if (st->faults != 0)
        return DeviceError(description() + ": fault " + fault_names(st->faults) + " during " + what + " at " +
                           deg_text(st->position_deg) + " (its event was lost)");
      const bool reached = std::abs(st->position_deg - move.target_deg) < 0.0005;
      return finish(st->position_deg, reached ? MoveOutcome::kReached : MoveOutcome::kStopped);
    }
    if (st->move_id != move.move_id && !st->moving && events_.empty())
      return FailedPrecondition(description() + ": " + what + " was replaced by move " + std::to_string(st->move_id));
  }
}

Result<MoveReport> RigDevice::home() {
  FRO_ASSIGN_OR_RETURN(StartedMove m, start_home());
  return wait_for_move(m);
}
Result<MoveReport> RigDevice::move_to(double degrees) {
  FRO_ASSIGN_OR_RETURN(StartedMove m, start_move_to(degrees));
  return wait_for_move(m);
}
Result<MoveReport> RigDevice::move_by(double delta_degrees) {
  FRO_ASSIGN_OR_RETURN(StartedMove m, start_move_by(delta_degrees));
  return wait_for_move(m);
}

Result<StageStatus> RigDevice::stop() {
  FRO_ASSIGN_OR_RETURN(Message reply, transact(StopRequest{}));
  (void)reply;
  return status();
}

Status RigDevice::set_panel_brightness(int layer, double level) {
  if (layer < 0 || layer >= identity_.layer_count)
    return InvalidArgument("panel brightness: layer " + std::to_string(layer) + ": " + description() + " drives " +
                           std::to_string(identity_.layer_count) + " layers (0.." + std::to_string(identity_.layer_count - 1) + ")");
  if (!std::isfinite(level) || level < 0 || level > 1)
    return InvalidArgument("panel brightness: level must be in [0, 1], got " + std::to_string(level));
  SetBrightness req;
  req.layer = static_cast<uint8_t>(layer);
  req.permille = static_cast<uint16_t>(std::lround(level * 1000));
  FRO_ASSIGN_OR_RETURN(Message reply, transact(req));
  const auto& r = std::get<BrightnessReply>(reply);
  if (r.layer != req.layer || r.permille != req.permille)
    return ProtocolError(description() + ": SET_BRIGHTNESS echoed layer " + std::to_string(r.layer) + " at " +
                         std::to_string(r.permille) + " permille, asked layer " + std::to_string(req.layer) + " at " +
                         std::to_string(req.permille));
  return Status::Ok();
}

Result<RigDevice::FrameSyncReport> RigDevice::frame_sync(uint32_t frame_id, int pulse_us) {
  if (pulse_us < 1 || pulse_us > 65535) return InvalidArgument("frame sync: pulse_us must be in [1, 65535], got " + std::to_string(pulse_us));
  FrameSync req;
  req.frame_id = frame_id;
  req.pulse_us = static_cast<uint16_t>(pulse_us);
  FRO_ASSIGN_OR_RETURN(Message reply, transact(req));
  const auto& r = std::get<FrameSyncReply>(reply);
  if (r.frame_id != frame_id)
    return ProtocolError(description() + ": FRAME_SYNC echoed frame " + std::to_string(r.frame_id) + ", sent " + std::to_string(frame_id));
  return FrameSyncReport{r.frame_id, r.device_time_us};
}

// ---- Registry ---------------------------------------------------------------------------------

void DeviceRegistry::add(const std::string& scheme, Factory factory) { factories_[scheme] = std::move(factory); }

Result<std::unique_ptr<RigDevice>> DeviceRegistry::open(const std::string& uri, const RigDeviceOptions& options) const {
  const auto colon = uri.find(':');
  if (colon == std::string::npos)
    return InvalidArgument("device URI '" + uri + "' has no scheme (expected usb:VID:PID[:SERIAL] or sim:)");
  const std::string scheme = uri.substr(0, colon);
  auto it = factories_.find(scheme);
  if (it == factories_.end()) {
    std::string known;
    for (const auto& s : schemes()) known += (known.empty() ? "" : ", ") + s;
    return NotFound("device URI '" + uri + "': no backend for scheme '" + scheme + "' (known: " + known + ")");
  }
  return it->second(uri.substr(colon + 1), options);
}

std::vector<std::string> DeviceRegistry::schemes() const {
  std::vector<std::string> out;
  for (const auto& [k, v] : factories_) out.push_back(k);
  return out;
}

}  // namespace fro::firmware
