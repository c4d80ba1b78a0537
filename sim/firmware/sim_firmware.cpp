#include "sim/firmware/sim_firmware.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace fro::sim {

using namespace fro::firmware;

namespace {
constexpr size_t kReplyCacheSize = 8;
constexpr int64_t kRealTimeSliceNs = 2'000'000;  // a real-clock read rechecks the firmware this often

NackReason nack_for(const Status& s) {
  return s.code() == ErrorCode::kParse ? NackReason::kBadRequest : NackReason::kUnknownType;
}
}  // namespace

Status validate(const SimFirmwareOptions& o) {
  FRO_RETURN_IF_ERROR(validate(o.stage));
  if (o.layer_count < 1 || o.layer_count > 8) return InvalidArgument("sim firmware: layer_count must be in [1, 8], got " + std::to_string(o.layer_count));
  if (o.serial.size() > kMaxSerialLength)
    return InvalidArgument("sim firmware: serial '" + o.serial + "' is longer than " + std::to_string(kMaxSerialLength) + " bytes");
  return Status::Ok();
}

Result<std::shared_ptr<SimFirmware>> SimFirmware::create(SimFirmwareOptions options) {
  FRO_RETURN_IF_ERROR(validate(options));
  return std::shared_ptr<SimFirmware>(new SimFirmware(std::move(options)));
}

SimFirmware::SimFirmware(SimFirmwareOptions options)
    : options_(std::move(options)),
      clock_(options_.clock ? options_.clock : std::make_shared<ManualClock>()),
      stage_([this] {
        StageOptions s = options_.stage;
        if (!s.initial_angle_deg) s.seed = options_.seed;
        return s;
      }(), clock_->now_ns()),
      rng_(options_.seed ^ 0xf1e2d3c4b5a69788ull),
      brightness_(static_cast<size_t>(options_.layer_count), 1.0) {}

int32_t SimFirmware::mdeg(double deg) const {
  const double v = std::round(deg * 1000.0);
  return static_cast<int32_t>(std::clamp(v, -2.0e9, 2.0e9));
}

bool SimFirmware::plugged_locked(int64_t now) const {
  if (!unplugged_) return true;
  return replug_at_ns_ && now >= *replug_at_ns_;
}

bool SimFirmware::plugged() const {
  std::lock_guard lock(mutex_);
  return plugged_locked(clock_->now_ns());
}

void SimFirmware::poll() {
  std::lock_guard lock(mutex_);
  poll_locked(clock_->now_ns());
}

void SimFirmware::poll_locked(int64_t now) {
  if (unplugged_ && replug_at_ns_ && now >= *replug_at_ns_) {
    unplugged_ = false;
    replug_at_ns_.reset();
  }
  std::optional<StageModel::Event> e = stage_.advance(now);
  if (!e) return;
  const int32_t pos = mdeg(e->position_deg);
  switch (e->kind) {
    case StageModel::EndKind::kReached: emit_event(MoveComplete{move_id_, pos, MoveOutcome::kReached}); break;
    case StageModel::EndKind::kStopped: emit_event(MoveComplete{move_id_, pos, MoveOutcome::kStopped}); break;
    case StageModel::EndKind::kHomed: emit_event(MoveComplete{move_id_, pos, MoveOutcome::kHomed}); break;
    case StageModel::EndKind::kLimitHit:
      faults_ |= kFaultHardLimit;
      emit_event(LimitHit{move_id_, pos, e->limit_which});
      break;
    case StageModel::EndKind::kStall:
      faults_ |= kFaultStall;
      stage_.clear_homed();
      emit_event(FaultEvent{move_id_, pos, faults_});
      break;
  }
}

std::optional<int64_t> SimFirmware::next_wakeup_ns() const {
  std::lock_guard lock(mutex_);
  std::optional<int64_t> t = stage_.next_event_ns();
  if (unplugged_ && replug_at_ns_ && (!t || *replug_at_ns_ < *t)) t = replug_at_ns_;
  return t;
}

void SimFirmware::on_bulk_out(std::span<const uint8_t> bytes) {
  std::lock_guard lock(mutex_);
  const int64_t now = clock_->now_ns();
  poll_locked(now);
  if (!plugged_locked(now) || unresponsive_) return;
  reader_.push(bytes);
  while (std::optional<Frame> f = reader_.next()) handle_frame(*f);
  stats_.bad_frames_received = reader_.stats().crc_errors + reader_.stats().header_errors;
}

std::vector<uint8_t> SimFirmware::take_bulk_in(size_t max_bytes) {
  std::lock_guard lock(mutex_);
  const int64_t now = clock_->now_ns();
  poll_locked(now);
  if (!plugged_locked(now) || out_.empty() || max_bytes == 0) return {};
  std::vector<uint8_t> chunk = std::move(out_.front());
  out_.pop_front();
  if (chunk.size() > max_bytes) {  // a short IN buffer: the rest goes in the next transfer
    out_.emplace_front(chunk.begin() + static_cast<std::ptrdiff_t>(max_bytes), chunk.end());
    chunk.resize(max_bytes);
  }
  return chunk;
}

void SimFirmware::handle_frame(const Frame& frame) {
  ++stats_.frames_received;
  if (!is_request(frame.type)) {
    send(encode_message(Nack{MessageType::kNack, NackReason::kUnknownType, message_type_name(frame.type) + " is not a request"},
                        frame.seq),
         true);
    return;
  }
  for (const CachedReply& c : cache_) {
    if (c.seq == frame.seq && c.type == frame.type && c.payload == frame.payload) {
      ++stats_.duplicates_answered;
      send(c.reply, true);
      return;
    }
  }
  Frame reply;
  Result<Message> request = decode_message(frame);
  if (!request.ok()) {
    reply = encode_message(Nack{frame.type, nack_for(request.status()), request.status().message()}, frame.seq);
  } else {
    ++stats_.requests_executed;
    reply = encode_message(execute(*request, frame.type), frame.seq);
  }
  if (frame.type != MessageType::kHello) {  // HELLO is idempotent and resets the cache itself
    cache_.push_back(CachedReply{frame.seq, frame.type, frame.payload, reply});
    if (cache_.size() > kReplyCacheSize) cache_.pop_front();
  }
  send(reply, true);
}

Message SimFirmware::execute(const Message& request, MessageType type) {
  const int64_t now = clock_->now_ns();
  auto nack = [type](NackReason reason, std::string text) -> Message { return Nack{type, reason, std::move(text)}; };
  if (const auto* hello = std::get_if<Hello>(&request)) {
    if (hello->max_version < kProtocolVersionMin || hello->min_version > kProtocolVersionMax)
      return nack(NackReason::kVersionMismatch, "device speaks " + std::to_string(kProtocolVersionMin) + ".." +
                                                    std::to_string(kProtocolVersionMax));
    if (!session_ || *session_ != hello->session_id) cache_.clear();
    session_ = hello->session_id;
    return HelloReply{std::min<uint8_t>(hello->max_version, kProtocolVersionMax), kProtocolVersionMin, kProtocolVersionMax};
  }
  if (!session_) return nack(NackReason::kNoSession, "say HELLO first");

  const auto& so = stage_.options();
  if (std::holds_alternative<IdentifyRequest>(request)) {
    Identity id;
    id.fw_major = options_.fw_major;
    id.fw_minor = options_.fw_minor;
    id.fw_patch = options_.fw_patch;
    id.capabilities = kCapStage | kCapHoming | kCapPanelBrightness | kCapFrameSync;
    id.soft_min_mdeg = mdeg(so.soft_min_deg);
    id.soft_max_mdeg = mdeg(so.soft_max_deg);
    id.max_speed_mdeg_s = static_cast<uint32_t>(mdeg(so.max_speed_deg_s));
    id.accel_mdeg_s2 = static_cast<uint32_t>(mdeg(so.accel_deg_s2));
    id.layer_count = static_cast<uint8_t>(options_.layer_count);
    id.serial = options_.serial;
    return id;
  }
  if (std::holds_alternative<StatusRequest>(request)) return status_locked(now);
  if (std::holds_alternative<HomeRequest>(request)) {
    if (stage_.moving()) return nack(NackReason::kBusy, "move " + std::to_string(move_id_) + " is under way; STOP first");
    faults_ = 0;
    ++move_id_;
    ++stats_.moves_started;
    stage_.start_home(now);
    return MoveAccepted{MessageType::kHomeReply, move_id_, 0};
  }
  if (const auto* abs = std::get_if<MoveAbsolute>(&request)) {
    if (stage_.moving()) return nack(NackReason::kBusy, "move " + std::to_string(move_id_) + " is under way; STOP first");
    if (faults_) return nack(NackReason::kFault, "fault latched (bits " + std::to_string(faults_) + "); HOME clears it");
    if (!stage_.homed()) return nack(NackReason::kNotHomed, "absolute moves need HOME first");
    const double target = millidegrees_to_degrees(abs->target_mdeg);
    if (target < so.soft_min_deg || target > so.soft_max_deg)
      return nack(NackReason::kOutOfLimits, "target " + std::to_string(target) + " deg outside [" + std::to_string(so.soft_min_deg) +
                                                ", " + std::to_string(so.soft_max_deg) + "]");
    ++move_id_;
    ++stats_.moves_started;
    stage_.start_move(target, now);
    return MoveAccepted{MessageType::kMoveAbsoluteReply, move_id_, abs->target_mdeg};
  }
  if (const auto* rel = std::get_if<MoveRelative>(&request)) {
    if (stage_.moving()) return nack(NackReason::kBusy, "move " + std::to_string(move_id_) + " is under way; STOP first");
    if (faults_ & kFaultStall) return nack(NackReason::kFault, "stalled; HOME clears it");
    const double here = std::round(stage_.position_deg(now) * 1000.0) / 1000.0;
    const double target = here + millidegrees_to_degrees(rel->delta_mdeg);
    if (stage_.homed() && (target < so.soft_min_deg || target > so.soft_max_deg))
      return nack(NackReason::kOutOfLimits, "target " + std::to_string(target) + " deg outside [" + std::to_string(so.soft_min_deg) +
                                                ", " + std::to_string(so.soft_max_deg) + "]");
    faults_ &= ~kFaultHardLimit;  // a jog may back off a pressed switch
    ++move_id_;
    ++stats_.moves_started;
    stage_.start_move(target, now);
    return MoveAccepted{MessageType::kMoveRelativeReply, move_id_, mdeg(target)};
  }
  if (std::holds_alternative<StopRequest>(request)) {
    const bool was_moving = stage_.stop(now);
    return StopReply{was_moving ? move_id_ : 0};
  }
  if (const auto* b = std::get_if<SetBrightness>(&request)) {
    if (b->layer >= options_.layer_count)
      return nack(NackReason::kUnsupported, "layer " + std::to_string(b->layer) + ": this device drives " +
                                                std::to_string(options_.layer_count) + " layers");
    brightness_[b->layer] = b->permille / 1000.0;
    return BrightnessReply{b->layer, b->permille};
  }
  if (const auto* fs = std::get_if<FrameSync>(&request)) {
    syncs_.push_back(FrameSyncRecord{fs->frame_id, fs->pulse_us, now});
    if (syncs_.size() > 4096) syncs_.erase(syncs_.begin());
    return FrameSyncReply{fs->frame_id, static_cast<uint64_t>(std::max<int64_t>(0, now) / 1000)};
  }
  return nack(NackReason::kUnknownType, message_type_name(type) + " is not handled by this firmware");
}

StatusReply SimFirmware::status_locked(int64_t now) const {
  StatusReply s;
  const auto& so = stage_.options();
  const double pos = stage_.position_deg(now);
  s.position_mdeg = mdeg(pos);
  s.target_mdeg = mdeg(stage_.target_deg());
  uint16_t flags = 0;
  if (stage_.moving()) flags |= kFlagMoving;
  if (stage_.homing()) flags |= kFlagHoming;
  if (stage_.homed()) flags |= kFlagHomed;
  if (stage_.at_hard_min(now)) flags |= kFlagHardLimitMin;
  if (stage_.at_hard_max(now)) flags |= kFlagHardLimitMax;
  if (stage_.homed() && pos <= so.soft_min_deg) flags |= kFlagSoftLimitMin;
  if (stage_.homed() && pos >= so.soft_max_deg) flags |= kFlagSoftLimitMax;
  s.flags = flags;
  s.faults = faults_;
  s.move_id = move_id_;
  return s;
}

bool SimFirmware::ReplyFault::take(MessageType reply) {
  if (count <= 0) return false;
  if (only && reply != reply_type(*only)) return false;
  --count;
  return true;
}

void SimFirmware::send(const Frame& frame, bool is_reply) {
  Frame f = frame;
  bool corrupt = false, truncate = false;
  if (is_reply) {
    ++stats_.replies_sent;
    if (drop_.take(f.type)) {
      ++stats_.replies_dropped;
      return;
    }
    if (wrong_seq_.take(f.type)) f.seq = static_cast<uint16_t>(f.seq + 1);
    corrupt = corrupt_.take(f.type);
    truncate = truncate_.take(f.type);
  }
  std::vector<uint8_t> bytes = encode_frame(f);
  if (corrupt) {
    ++stats_.frames_corrupted;
    // Any byte after the sync: the CRC no longer matches (the frame is dropped by the host).
    const size_t at = 2 + std::uniform_int_distribution<size_t>(0, bytes.size() - 3)(rng_);
    bytes[at] ^= static_cast<uint8_t>(1u << std::uniform_int_distribution<int>(0, 7)(rng_));
  }
  if (truncate) {
    ++stats_.frames_corrupted;
    bytes.resize(bytes.size() / 2);
  }
  out_.push_back(std::move(bytes));
  if (out_.size() > 256) out_.pop_front();  // nobody reading: keep the newest
}

void SimFirmware::emit_event(const Message& event) {
  ++event_seq_;
  if (drop_events_ > 0) {
    --drop_events_;
    return;
  }
  if (unplugged_) return;
  ++stats_.events_sent;
  send(encode_message(event, event_seq_), false);
}

double SimFirmware::true_mechanical_angle_deg() const {
  std::lock_guard lock(mutex_);
  return stage_.true_angle_deg(clock_->now_ns());
}
double SimFirmware::reported_position_deg() const {
  std::lock_guard lock(mutex_);
  return stage_.position_deg(clock_->now_ns());
}
bool SimFirmware::homed() const {
  std::lock_guard lock(mutex_);
  return stage_.homed();
}
bool SimFirmware::moving() const {
  std::lock_guard lock(mutex_);
  const auto end = stage_.next_event_ns();
  return end && clock_->now_ns() < *end;
}
double SimFirmware::panel_brightness(int layer) const {
  std::lock_guard lock(mutex_);
  if (layer < 0 || layer >= static_cast<int>(brightness_.size())) return std::numeric_limits<double>::quiet_NaN();
  return brightness_[static_cast<size_t>(layer)];
}
std::vector<FrameSyncRecord> SimFirmware::frame_syncs() const {
  std::lock_guard lock(mutex_);
  return syncs_;
}
SimFirmwareStats SimFirmware::stats() const {
  std::lock_guard lock(mutex_);
  return stats_;
}

void SimFirmware::unplug(std::optional<std::chrono::nanoseconds> replug_after) {
  std::lock_guard lock(mutex_);
  const int64_t now = clock_->now_ns();
  poll_locked(now);
  unplugged_ = true;
  replug_at_ns_ = replug_after ? std::optional<int64_t>(now + replug_after->count()) : std::nullopt;
  out_.clear();
  reader_.clear();
  stage_.stop(now);  // nobody is watching the stage any more
}
void SimFirmware::replug() {
  std::lock_guard lock(mutex_);
  unplugged_ = false;
  replug_at_ns_.reset();
}
void SimFirmware::inject_stall(double fraction) {
  std::lock_guard lock(mutex_);
  stage_.inject_stall(fraction);
}
void SimFirmware::drop_replies(int n, std::optional<MessageType> only) {
  std::lock_guard lock(mutex_);
  drop_ = {n, only};
}
void SimFirmware::set_unresponsive(bool on) {
  std::lock_guard lock(mutex_);
  unresponsive_ = on;
}
void SimFirmware::corrupt_replies(int n, std::optional<MessageType> only) {
  std::lock_guard lock(mutex_);
  corrupt_ = {n, only};
}
void SimFirmware::truncate_replies(int n, std::optional<MessageType> only) {
  std::lock_guard lock(mutex_);
  truncate_ = {n, only};
}
void SimFirmware::wrong_seq_replies(int n, std::optional<MessageType> only) {
  std::lock_guard lock(mutex_);
  wrong_seq_ = {n, only};
}
void SimFirmware::drop_events(int n) {
  std::lock_guard lock(mutex_);
  drop_events_ = n;
}
void SimFirmware::reset() {
  std::lock_guard lock(mutex_);
  const int64_t now = clock_->now_ns();
  poll_locked(now);
  stage_.stop(now);
  stage_.advance(std::numeric_limits<int64_t>::max() / 4);
  stage_.clear_homed();
  session_.reset();
  cache_.clear();
  out_.clear();
  reader_.clear();
  faults_ = 0;
}

// ---- SimTransport ----------------------------------------------------------------------------

Status SimTransport::write(std::span<const uint8_t> bytes, std::chrono::milliseconds /*timeout*/) {
  if (!firmware_->plugged()) return Disconnected("sim: the simulated device is unplugged");
  firmware_->on_bulk_out(bytes);
  return Status::Ok();
}

Result<std::vector<uint8_t>> SimTransport::read(std::chrono::milliseconds timeout) {
  SimClock& clock = firmware_->clock();
  const int64_t deadline = clock.now_ns() + static_cast<int64_t>(timeout.count()) * 1'000'000;
  while (true) {
    if (!firmware_->plugged()) return Disconnected("sim: the simulated device is unplugged");
    std::vector<uint8_t> bytes = firmware_->take_bulk_in(512);
    if (!bytes.empty()) return bytes;
    const int64_t now = clock.now_ns();
    if (now >= deadline) return Timeout("sim: no bytes within " + std::to_string(timeout.count()) + " ms");
    int64_t until = deadline;
    if (auto wake = firmware_->next_wakeup_ns(); wake && *wake < until) until = std::max(*wake, now);
    // A real clock rechecks often: another thread may unplug or send meanwhile.
    if (!clock.is_manual()) until = std::min(until, now + kRealTimeSliceNs);
    clock.wait_until(until);
  }
}

Status SimTransport::reopen() {
  firmware_->poll();
  if (!firmware_->plugged()) return NotFound("sim: the simulated device is unplugged");
  return Status::Ok();
}

firmware::RigDeviceOptions sim_device_options(const std::shared_ptr<SimFirmware>& firmware, firmware::RigDeviceOptions base) {
  std::weak_ptr<SimFirmware> weak = firmware;
  base.clock_ns = [weak]() -> int64_t {
    auto fw = weak.lock();
    return fw ? fw->clock().now_ns() : 0;
  };
  base.sleep_ns = [weak](int64_t ns) {
    if (auto fw = weak.lock()) fw->clock().wait_until(fw->clock().now_ns() + ns);
  };
  return base;
}

void add_firmware_backend(firmware::DeviceRegistry& registry, std::shared_ptr<SimFirmware> firmware) {
  registry.add("sim", [firmware](const std::string& rest,
                                 const firmware::RigDeviceOptions& options) -> Result<std::unique_ptr<firmware::RigDevice>> {
    if (!rest.empty()) return InvalidArgument("device URI 'sim:" + rest + "': the simulated device takes no address (use 'sim:')");
    if (!firmware) return FailedPrecondition("sim: no simulated firmware was given to the registry");
    return firmware::RigDevice::open(std::make_unique<SimTransport>(firmware), sim_device_options(firmware, options));
  });
}

}  // namespace fro::sim
