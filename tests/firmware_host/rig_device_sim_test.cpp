// RigDevice against the simulated firmware, through the in-memory transport (the seam, no USB).
// The firmware runs on a ManualClock: waits jump simulated time, so these run in milliseconds.
#include <gtest/gtest.h>

#include <cmath>

#include "firmware-host/rig_device.h"
#include "sim/firmware/sim_firmware.h"

namespace fro {
namespace {

using firmware::MessageType;
using firmware::MoveOutcome;
using firmware::RigDevice;
using sim::SimFirmware;

struct SimRigDevice {
  std::shared_ptr<sim::ManualClock> clock = std::make_shared<sim::ManualClock>();
  std::shared_ptr<SimFirmware> fw;
  std::unique_ptr<RigDevice> dev;

  explicit SimRigDevice(sim::SimFirmwareOptions o = {}, firmware::RigDeviceOptions d = {}) {
    o.clock = clock;
    if (!o.stage.initial_angle_deg) o.stage.initial_angle_deg = 7.5;
    auto created = SimFirmware::create(o);
    EXPECT_TRUE(created.ok()) << created.status().to_string();
    fw = *created;
    d.session_id = 0x1234;
    auto opened = RigDevice::open(std::make_unique<sim::SimTransport>(fw), sim::sim_device_options(fw, d));
    EXPECT_TRUE(opened.ok()) << opened.status().to_string();
    if (opened.ok()) dev = std::move(opened).value();
  }
  double sim_s() const { return clock->now_ns() * 1e-9; }
};

// Rest-to-rest trapezoid duration: the reference the simulated times are checked against.
double trapezoid_s(double distance, double v, double a) {
  distance = std::abs(distance);
  if (distance >= v * v / a) return 2 * v / a + (distance - v * v / a) / v;
  return 2 * std::sqrt(distance / a);
}

TEST(RigDeviceSim, OpenSaysHelloAndReadsIdentityAndStatus) {
  SimRigDevice rig;
  ASSERT_TRUE(rig.dev);
  const auto& id = rig.dev->identity();
  EXPECT_EQ(id.protocol_version, 1);
  EXPECT_EQ(id.firmware_version, "1.0.0");
  EXPECT_EQ(id.serial, "FRO-SIM-0001");
  EXPECT_EQ(id.layer_count, 2);
  EXPECT_DOUBLE_EQ(id.soft_min_deg, -60);
  EXPECT_DOUBLE_EQ(id.soft_max_deg, 60);
  EXPECT_DOUBLE_EQ(id.max_speed_deg_s, 20);
  EXPECT_TRUE(id.capabilities & firmware::kCapStage);
  EXPECT_FALSE(rig.dev->last_status().homed);
  EXPECT_DOUBLE_EQ(rig.dev->last_status().position_deg, 0.0);  // the count starts at power-up
  EXPECT_EQ(rig.dev->description(), "sim:");
}

TEST(RigDeviceSim, HomeAndMoveTakeTheTrapezoidTimeAndLandOnTarget) {
  SimRigDevice rig;
  ASSERT_TRUE(rig.dev);
  Result<firmware::MoveReport> home = rig.dev->home();
  ASSERT_TRUE(home.ok()) << home.status().to_string();
  EXPECT_EQ(home->outcome, MoveOutcome::kHomed);
  EXPECT_DOUBLE_EQ(home->end_deg, 0.0);
  // From 7.5 deg: back off to -1 at 20 deg/s, then approach 0 at 10 deg/s.
  const double expected_home = trapezoid_s(8.5, 20, 80) + trapezoid_s(1.0, 10, 80);
  EXPECT_NEAR(home->duration_s, expected_home, 1e-3);
  EXPECT_TRUE(rig.fw->homed());
  EXPECT_NEAR(rig.fw->true_mechanical_angle_deg(), 0.0, 0.01 + 1e-9);

  Result<firmware::MoveReport> move = rig.dev->move_to(5.0);
  ASSERT_TRUE(move.ok()) << move.status().to_string();
  EXPECT_EQ(move->outcome, MoveOutcome::kReached);
  EXPECT_DOUBLE_EQ(move->end_deg, 5.0);
  EXPECT_NEAR(move->duration_s, trapezoid_s(5, 20, 80), 1e-3);
  EXPECT_EQ(move->status_polls, 0);  // the event ended the wait, not a poll
  Result<firmware::StageStatus> st = rig.dev->status();
  ASSERT_TRUE(st.ok());
  EXPECT_DOUBLE_EQ(st->position_deg, 5.0);
  EXPECT_FALSE(st->moving);
  EXPECT_TRUE(st->homed);
  EXPECT_EQ(rig.fw->stats().moves_started, 2u);
}

TEST(RigDeviceSim, BacklashMakesTheOutputLagAfterAReversal) {
  sim::SimFirmwareOptions o;
  o.stage.backlash_deg = 0.2;
  SimRigDevice rig(o);
  ASSERT_TRUE(rig.dev && rig.dev->home().ok());
  ASSERT_TRUE(rig.dev->move_to(5.0).ok());
  EXPECT_NEAR(rig.fw->true_mechanical_angle_deg(), 5.0 - 0.1, 1e-9);  // approached from below
  ASSERT_TRUE(rig.dev->move_to(10.0).ok());
  ASSERT_TRUE(rig.dev->move_to(5.0).ok());
  EXPECT_NEAR(rig.fw->true_mechanical_angle_deg(), 5.0 + 0.1, 1e-9);  // from above: lags the other way
  EXPECT_DOUBLE_EQ(rig.dev->last_status().position_deg, 5.0);        // the motor count does not see it
}

TEST(RigDeviceSim, AbsoluteMoveBeforeHomingIsRefusedButAJogWorks) {
  SimRigDevice rig;
  ASSERT_TRUE(rig.dev);
  const uint64_t started = rig.fw->stats().moves_started;
  Result<firmware::MoveReport> r = rig.dev->move_to(3.0);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), ErrorCode::kFailedPrecondition);
  EXPECT_NE(r.status().message().find("not homed"), std::string::npos) << r.status().message();
  EXPECT_EQ(rig.fw->stats().moves_started, started);
  Result<firmware::MoveReport> jog = rig.dev->move_by(-2.0);
  ASSERT_TRUE(jog.ok()) << jog.status().to_string();
  EXPECT_DOUBLE_EQ(jog->end_deg, -2.0);
  EXPECT_NEAR(rig.fw->true_mechanical_angle_deg(), 5.5, 0.011);
}

TEST(RigDeviceSim, SoftLimitsAreCheckedBeforeAnythingIsSent) {
  SimRigDevice rig;
  ASSERT_TRUE(rig.dev && rig.dev->home().ok());
  ASSERT_TRUE(rig.dev->move_to(50.0).ok());
  const auto before = rig.fw->stats();
  Result<firmware::MoveReport> r = rig.dev->move_to(61.0);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), ErrorCode::kOutOfRange);
  EXPECT_NE(r.status().message().find("beyond the soft limits [-60.000 deg, 60.000 deg]"), std::string::npos)
      << r.status().message();
  EXPECT_NE(r.status().message().find("nothing was sent"), std::string::npos);
  Result<firmware::MoveReport> rel = rig.dev->move_by(15.0);  // 50 + 15 > 60
  ASSERT_FALSE(rel.ok());
  EXPECT_EQ(rel.status().code(), ErrorCode::kOutOfRange);
  const auto after = rig.fw->stats();
  EXPECT_EQ(after.moves_started, before.moves_started);
  // Only the two status reads reached the device.
  EXPECT_EQ(after.requests_executed, before.requests_executed + 2);
  EXPECT_TRUE(rig.dev->move_to(60.0).ok());  // the limit itself is allowed
}

TEST(RigDeviceSim, ARetriedMoveNeverMovesTheStageTwice) {
  SimRigDevice rig;
  ASSERT_TRUE(rig.dev && rig.dev->home().ok());
  rig.fw->drop_replies(1, MessageType::kMoveRelative);  // the device moves, its answer is lost
  Result<firmware::MoveReport> r = rig.dev->move_by(5.0);
  ASSERT_TRUE(r.ok()) << r.status().to_string();
  EXPECT_DOUBLE_EQ(r->end_deg, 5.0);  // not 10
  EXPECT_EQ(rig.fw->stats().moves_started, 2u);  // home + this move, once
  EXPECT_EQ(rig.fw->stats().duplicates_answered, 1u);
  EXPECT_GE(rig.dev->stats().retries, 1u);
  EXPECT_DOUBLE_EQ(rig.fw->reported_position_deg(), 5.0);
}

TEST(RigDeviceSim, ACorruptedReplyIsDroppedAndTheRetryGetsTheCachedAnswer) {
  SimRigDevice rig;
  ASSERT_TRUE(rig.dev && rig.dev->home().ok());
  rig.fw->corrupt_replies(1, MessageType::kMoveAbsolute);
  Result<firmware::MoveReport> r = rig.dev->move_to(-5.0);
  ASSERT_TRUE(r.ok()) << r.status().to_string();
  EXPECT_DOUBLE_EQ(r->end_deg, -5.0);
  EXPECT_EQ(rig.dev->stats().frames.crc_errors, 1u);
  EXPECT_EQ(rig.fw->stats().moves_started, 2u);
  EXPECT_EQ(rig.fw->stats().duplicates_answered, 1u);
}

TEST(RigDeviceSim, ATruncatedReplyIsResynchronisedPast) {
  SimRigDevice rig;
  ASSERT_TRUE(rig.dev);
  rig.fw->truncate_replies(1, MessageType::kGetStatus);
  Result<firmware::StageStatus> st = rig.dev->status();
  ASSERT_TRUE(st.ok()) << st.status().to_string();
  EXPECT_GE(rig.dev->stats().retries, 1u);
  EXPECT_GE(rig.dev->stats().frames.skipped_bytes, 1u);
  // And the stream is clean afterwards.
  EXPECT_TRUE(rig.dev->status().ok());
}

TEST(RigDeviceSim, AReplyWithTheWrongSequenceNumberIsDiscarded) {
  SimRigDevice rig;
  ASSERT_TRUE(rig.dev && rig.dev->home().ok());
  rig.fw->wrong_seq_replies(1, MessageType::kMoveRelative);
  Result<firmware::MoveReport> r = rig.dev->move_by(3.0);
  ASSERT_TRUE(r.ok()) << r.status().to_string();
  EXPECT_DOUBLE_EQ(r->end_deg, 3.0);
  EXPECT_GE(rig.dev->stats().stale_replies, 1u);
  EXPECT_EQ(rig.fw->stats().moves_started, 2u);
}

TEST(RigDeviceSim, ADeviceThatNeverAnswersTimesOutAfterTheRetries) {
  SimRigDevice rig;
  ASSERT_TRUE(rig.dev);
  rig.fw->set_unresponsive(true);
  const double t0 = rig.sim_s();
  Result<firmware::StageStatus> st = rig.dev->status();
  ASSERT_FALSE(st.ok());
  EXPECT_EQ(st.status().code(), ErrorCode::kTimeout);
  EXPECT_NE(st.status().message().find("no answer to GET_STATUS"), std::string::npos) << st.status().message();
  EXPECT_NE(st.status().message().find("after 3 attempts of 250 ms"), std::string::npos) << st.status().message();
  EXPECT_NEAR(rig.sim_s() - t0, 0.75, 0.01);  // three attempts, simulated time
  EXPECT_EQ(rig.dev->stats().timeouts, 3u);
  rig.fw->set_unresponsive(false);
  EXPECT_TRUE(rig.dev->status().ok());
}

TEST(RigDeviceSim, ALostMoveCompleteEventIsCaughtByTheStatusPoll) {
  SimRigDevice rig;
  ASSERT_TRUE(rig.dev && rig.dev->home().ok());
  rig.fw->drop_events(1);
  Result<firmware::MoveReport> r = rig.dev->move_to(20.0);
  ASSERT_TRUE(r.ok()) << r.status().to_string();
  EXPECT_EQ(r->outcome, MoveOutcome::kReached);
  EXPECT_GE(r->status_polls, 1);
  EXPECT_DOUBLE_EQ(r->end_deg, 20.0);
}

TEST(RigDeviceSim, UnplugMidMoveReconnectsAndReReadsTheState) {
  SimRigDevice rig;
  ASSERT_TRUE(rig.dev && rig.dev->home().ok());
  Result<RigDevice::StartedMove> m = rig.dev->start_move_to(40.0);
  ASSERT_TRUE(m.ok()) << m.status().to_string();
  rig.clock->advance(std::chrono::milliseconds(1000));
  rig.fw->unplug(std::chrono::milliseconds(300));  // the stage decelerates; the cable is back 0.3 s later
  Result<firmware::MoveReport> r = rig.dev->wait_for_move(*m);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), ErrorCode::kDisconnected);
  EXPECT_NE(r.status().message().find("went away during move"), std::string::npos) << r.status().message();
  EXPECT_NE(r.status().message().find("reconnected: the stage is at"), std::string::npos) << r.status().message();
  EXPECT_EQ(rig.dev->stats().reconnects, 1u);
  const auto& st = rig.dev->last_status();
  EXPECT_FALSE(st.moving);
  EXPECT_TRUE(st.homed);
  EXPECT_GT(st.position_deg, 5.0);
  EXPECT_LT(st.position_deg, 40.0);
  // The device is usable again.
  Result<firmware::MoveReport> again = rig.dev->move_to(0.0);
  ASSERT_TRUE(again.ok()) << again.status().to_string();
  EXPECT_DOUBLE_EQ(again->end_deg, 0.0);
}

TEST(RigDeviceSim, AnUnplugThatLastsGivesAClearErrorAndTheNextCallReconnects) {
  SimRigDevice rig;
  ASSERT_TRUE(rig.dev);
  rig.fw->unplug();
  Result<firmware::StageStatus> st = rig.dev->status();
  ASSERT_FALSE(st.ok());
  EXPECT_EQ(st.status().code(), ErrorCode::kDisconnected);
  EXPECT_NE(st.status().message().find("did not come back"), std::string::npos) << st.status().message();
  EXPECT_NE(st.status().message().find("reconnect failed after"), std::string::npos) << st.status().message();
  rig.fw->replug();
  Result<firmware::StageStatus> back = rig.dev->status();
  ASSERT_TRUE(back.ok()) << back.status().to_string();
  EXPECT_EQ(rig.dev->stats().reconnects, 1u);  // the in-memory pipe keeps no connection to rebuild
}

TEST(RigDeviceSim, AHardLimitHitIsAnErrorAndTheStageCanBackOff) {
  sim::SimFirmwareOptions o;
  o.stage.initial_angle_deg = 0.0;
  SimRigDevice rig(o);
  ASSERT_TRUE(rig.dev);
  // Unhomed, soft limits do not apply: a long jog reaches the switch at -70 deg.
  Result<firmware::MoveReport> r = rig.dev->move_by(-80.0);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), ErrorCode::kDevice);
  EXPECT_NE(r.status().message().find("ran into the minimum limit switch at -70.000 deg"), std::string::npos)
      << r.status().message();
  EXPECT_TRUE(rig.dev->last_status().hard_limit_min);
  EXPECT_TRUE(rig.dev->last_status().faults & firmware::kFaultHardLimit);
  EXPECT_NEAR(rig.fw->true_mechanical_angle_deg(), -70.0, 0.011);
  Result<firmware::MoveReport> off = rig.dev->move_by(5.0);
  ASSERT_TRUE(off.ok()) << off.status().to_string();
  EXPECT_TRUE(rig.dev->home().ok());
}

TEST(RigDeviceSim, AStallIsAFaultThatLosesHoming) {
  SimRigDevice rig;
  ASSERT_TRUE(rig.dev && rig.dev->home().ok());
  rig.fw->inject_stall(0.5);
  Result<firmware::MoveReport> r = rig.dev->move_to(30.0);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), ErrorCode::kDevice);
  EXPECT_NE(r.status().message().find("fault stall"), std::string::npos) << r.status().message();
  EXPECT_NE(r.status().message().find("home again"), std::string::npos);
  EXPECT_FALSE(rig.fw->homed());
  EXPECT_EQ(rig.dev->move_to(10.0).status().code(), ErrorCode::kFailedPrecondition);
  ASSERT_TRUE(rig.dev->home().ok());
  EXPECT_TRUE(rig.dev->move_to(10.0).ok());
}

TEST(RigDeviceSim, StopEndsAMoveEarlyAndAMoveWhileMovingIsBusy) {
  SimRigDevice rig;
  ASSERT_TRUE(rig.dev && rig.dev->home().ok());
  Result<RigDevice::StartedMove> m = rig.dev->start_move_to(50.0);
  ASSERT_TRUE(m.ok());
  rig.clock->advance(std::chrono::milliseconds(500));
  Result<RigDevice::StartedMove> second = rig.dev->start_move_to(10.0);
  ASSERT_FALSE(second.ok());
  EXPECT_EQ(second.status().code(), ErrorCode::kFailedPrecondition);
  EXPECT_NE(second.status().message().find("busy"), std::string::npos) << second.status().message();
  Result<firmware::StageStatus> st = rig.dev->stop();
  ASSERT_TRUE(st.ok()) << st.status().to_string();
  Result<firmware::MoveReport> r = rig.dev->wait_for_move(*m);
  ASSERT_TRUE(r.ok()) << r.status().to_string();
  EXPECT_EQ(r->outcome, MoveOutcome::kStopped);
  EXPECT_LT(r->end_deg, 50.0);
  EXPECT_GT(r->end_deg, 5.0);
}

TEST(RigDeviceSim, PanelBrightnessAndFrameSyncReachTheDevice) {
  SimRigDevice rig;
  ASSERT_TRUE(rig.dev);
  ASSERT_TRUE(rig.dev->set_panel_brightness(1, 0.25).ok());
  EXPECT_DOUBLE_EQ(rig.fw->panel_brightness(1), 0.25);
  EXPECT_DOUBLE_EQ(rig.fw->panel_brightness(0), 1.0);
  Status bad_layer = rig.dev->set_panel_brightness(2, 0.5);
  EXPECT_EQ(bad_layer.code(), ErrorCode::kInvalidArgument);
  EXPECT_NE(bad_layer.message().find("layer 2"), std::string::npos) << bad_layer.message();
  EXPECT_EQ(rig.dev->set_panel_brightness(0, 1.5).code(), ErrorCode::kInvalidArgument);
  EXPECT_EQ(rig.dev->set_panel_brightness(0, std::nan("")).code(), ErrorCode::kInvalidArgument);
  rig.clock->advance(std::chrono::milliseconds(1234));
  Result<RigDevice::FrameSyncReport> fs = rig.dev->frame_sync(77, 150);
  ASSERT_TRUE(fs.ok()) << fs.status().to_string();
  EXPECT_EQ(fs->frame_id, 77u);
  EXPECT_EQ(fs->device_time_us, static_cast<uint64_t>(rig.clock->now_ns() / 1000));
  ASSERT_EQ(rig.fw->frame_syncs().size(), 1u);
  EXPECT_EQ(rig.fw->frame_syncs()[0].pulse_us, 150);
  EXPECT_EQ(rig.dev->frame_sync(1, 0).status().code(), ErrorCode::kInvalidArgument);
}

TEST(RigDeviceSim, ADeviceThatRestartedIsGreetedAgain) {
  SimRigDevice rig;
  ASSERT_TRUE(rig.dev && rig.dev->home().ok());
  rig.fw->reset();  // power cycle: forgets the session and homing
  Result<firmware::StageStatus> st = rig.dev->status();
  ASSERT_TRUE(st.ok()) << st.status().to_string();
  EXPECT_FALSE(st->homed);
}

TEST(RigDeviceSim, OptionsAreValidatedUpFront) {
  firmware::RigDeviceOptions o;
  o.max_attempts = 0;
  EXPECT_EQ(firmware::validate(o).code(), ErrorCode::kInvalidArgument);
  o = {};
  o.reply_timeout = std::chrono::milliseconds(0);
  EXPECT_NE(firmware::validate(o).message().find("reply_timeout"), std::string::npos);
  EXPECT_EQ(RigDevice::open(nullptr).status().code(), ErrorCode::kInvalidArgument);
  sim::SimFirmwareOptions s;
  s.stage.accel_deg_s2 = -1;
  EXPECT_NE(SimFirmware::create(s).status().message().find("stage.accel_deg_s2"), std::string::npos);
  s = {};
  s.stage.initial_angle_deg = 80;
  EXPECT_NE(SimFirmware::create(s).status().message().find("outside the limit switches"), std::string::npos);
}

TEST(RigDeviceSim, RegistryOpensSimAndNamesWhatItCannotOpen) {
  auto clock = std::make_shared<sim::ManualClock>();
  sim::SimFirmwareOptions o;
  o.clock = clock;
  auto fw = SimFirmware::create(o);
  ASSERT_TRUE(fw.ok());
  firmware::DeviceRegistry registry;
  sim::add_firmware_backend(registry, *fw);
  Result<std::unique_ptr<RigDevice>> dev = registry.open("sim:");
  ASSERT_TRUE(dev.ok()) << dev.status().to_string();
  EXPECT_TRUE((*dev)->status().ok());
  EXPECT_EQ(registry.open("sim:x").status().code(), ErrorCode::kInvalidArgument);
  EXPECT_EQ(registry.open("nothing").status().code(), ErrorCode::kInvalidArgument);
  Result<std::unique_ptr<RigDevice>> unknown = registry.open("serial:/dev/ttyACM0");
  EXPECT_EQ(unknown.status().code(), ErrorCode::kNotFound);
  EXPECT_NE(unknown.status().message().find("known: sim"), std::string::npos) << unknown.status().message();
}

TEST(RigDeviceSim, TheStagePowerUpAngleIsDeterministicFromTheSeed) {
  auto angle = [](uint64_t seed) {
    sim::SimFirmwareOptions o;
    o.seed = seed;
    return (*SimFirmware::create(o))->true_mechanical_angle_deg();
  };
  EXPECT_EQ(angle(3), angle(3));
  EXPECT_NE(angle(3), angle(4));
  EXPECT_LE(std::abs(angle(5)), 20.0);
}

}  // namespace
}  // namespace fro
