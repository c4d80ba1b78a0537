// RigDevice through the REAL libusb path (UsbTransport, usbfs ioctls) against a umockdev-emulated
// device whose far end is the simulated firmware (../shared/design/stand-ins.md). Run under
// umockdev-wrapper (tests/firmware_host/CMakeLists.txt does); elsewhere every test skips, saying why.
#include <gtest/gtest.h>

#include <atomic>
#include <filesystem>
#include <thread>

#include "firmware-host/rig_device.h"
#include "firmware-host/usb/umockdev_device.h"
#include "firmware-host/usb/usb_transport.h"
#include "sim/firmware/sim_firmware.h"

namespace fro {
namespace {

using firmware::MessageType;
using firmware::RigDevice;
using firmware::UmockdevUsbDevice;

constexpr double kSpeedup = 20.0;  // the firmware's clock runs 20x real time: moves end sooner

class UsbUmockdev : public ::testing::Test {
 protected:
  void SetUp() override {
    if (!UmockdevUsbDevice::in_mock_environment())
      GTEST_SKIP() << "not running under umockdev-wrapper: the emulated USB device needs it (ctest runs this suite "
                      "as firmware_host.usb_umockdev under the wrapper)";
    sim::SimFirmwareOptions o;
    o.clock = std::make_shared<sim::RealTimeClock>(kSpeedup);
    o.stage.initial_angle_deg = 4.0;
    o.serial = "FRO-USB-0007";
    auto fw = sim::SimFirmware::create(o);
    ASSERT_TRUE(fw.ok()) << fw.status().to_string();
    fw_ = *fw;
    auto usb = UmockdevUsbDevice::create(fw_);
    ASSERT_TRUE(usb.ok()) << usb.status().to_string();
    usb_ = std::move(usb).value();
    firmware::add_hardware_backends(registry_);
  }

  Result<std::unique_ptr<RigDevice>> open(firmware::RigDeviceOptions o = {}) { return registry_.open("usb:1209:0001", o); }
  // A host that retries every 20 ms for 3 s after the cable is pulled.
  static firmware::RigDeviceOptions reconnecting() {
    firmware::RigDeviceOptions o;
    o.reconnect_timeout = std::chrono::milliseconds(3000);
    o.reconnect_interval = std::chrono::milliseconds(20);
    return o;
  }

  std::shared_ptr<sim::SimFirmware> fw_;
  std::unique_ptr<UmockdevUsbDevice> usb_;
  firmware::DeviceRegistry registry_;
};

TEST_F(UsbUmockdev, OpensThroughLibusbAndReadsIdentity) {
  Result<std::unique_ptr<RigDevice>> dev = open();
  ASSERT_TRUE(dev.ok()) << dev.status().to_string();
  EXPECT_EQ((*dev)->identity().serial, "FRO-USB-0007");
  EXPECT_EQ((*dev)->identity().protocol_version, 1);
  EXPECT_NE((*dev)->description().find("usb:1209:0001 (bus 1 device 2)"), std::string::npos) << (*dev)->description();
  EXPECT_GT(usb_->counters().reaped, 0u);  // it really went through usbfs
  EXPECT_GE(fw_->stats().requests_executed, 3u);  // HELLO, IDENTIFY, GET_STATUS
}

TEST_F(UsbUmockdev, HomesAndMovesOverUsb) {
  Result<std::unique_ptr<RigDevice>> dev = open();
  ASSERT_TRUE(dev.ok()) << dev.status().to_string();
  Result<firmware::MoveReport> home = (*dev)->home();
  ASSERT_TRUE(home.ok()) << home.status().to_string();
  EXPECT_EQ(home->outcome, firmware::MoveOutcome::kHomed);
  Result<firmware::MoveReport> move = (*dev)->move_to(5.0);
  ASSERT_TRUE(move.ok()) << move.status().to_string();
  EXPECT_DOUBLE_EQ(move->end_deg, 5.0);
  EXPECT_NEAR(fw_->true_mechanical_angle_deg(), 5.0, 0.011);
  ASSERT_TRUE((*dev)->set_panel_brightness(0, 0.5).ok());
  EXPECT_DOUBLE_EQ(fw_->panel_brightness(0), 0.5);
  EXPECT_TRUE((*dev)->frame_sync(3).ok());
}

TEST_F(UsbUmockdev, AnAbsentDeviceIsNotFoundByItsAddress) {
  Result<std::unique_ptr<RigDevice>> dev = registry_.open("usb:1209:00ff");
  ASSERT_FALSE(dev.ok());
  EXPECT_EQ(dev.status().code(), ErrorCode::kNotFound);
  EXPECT_NE(dev.status().message().find("no USB device 1209:00ff"), std::string::npos) << dev.status().message();
  EXPECT_EQ(registry_.open("usb:12z9:0001").status().code(), ErrorCode::kInvalidArgument);
}

TEST_F(UsbUmockdev, CorruptedAndWrongSequenceRepliesAreRetriedOverUsb) {
  Result<std::unique_ptr<RigDevice>> dev = open();
  ASSERT_TRUE(dev.ok()) << dev.status().to_string();
  fw_->corrupt_replies(1, MessageType::kGetStatus);
  ASSERT_TRUE((*dev)->status().ok());
  EXPECT_EQ((*dev)->stats().frames.crc_errors, 1u);
  fw_->wrong_seq_replies(1, MessageType::kGetStatus);
  ASSERT_TRUE((*dev)->status().ok());
  EXPECT_GE((*dev)->stats().stale_replies, 1u);
}

TEST_F(UsbUmockdev, ADeviceThatNeverAnswersTimesOut) {
  firmware::RigDeviceOptions o;
  o.reply_timeout = std::chrono::milliseconds(40);
  Result<std::unique_ptr<RigDevice>> dev = open(o);
  ASSERT_TRUE(dev.ok()) << dev.status().to_string();
  fw_->set_unresponsive(true);
  Result<firmware::StageStatus> st = (*dev)->status();
  ASSERT_FALSE(st.ok());
  EXPECT_EQ(st.status().code(), ErrorCode::kTimeout);
  EXPECT_NE(st.status().message().find("no answer to GET_STATUS"), std::string::npos) << st.status().message();
  EXPECT_GT(usb_->counters().discarded, 0u);  // libusb cancelled the timed-out IN transfers
  fw_->set_unresponsive(false);
  EXPECT_TRUE((*dev)->status().ok());
}

// The cable is pulled mid-move, then put back. `bus_first` removes the node before the firmware
// notices, so the transfer libusb has in flight can only end through the emulated kernel's
// "reap after disconnect" (-ENODEV); a lost URB would hang libusb here (CI saw it under ASan).
class UsbUmockdevUnplug : public UsbUmockdev, public ::testing::WithParamInterface<bool> {};

TEST_P(UsbUmockdevUnplug, MidMoveReconnectsAfterReplugAndReReadsState) {
  const bool bus_first = GetParam();
  Result<std::unique_ptr<RigDevice>> dev = open(reconnecting());
  ASSERT_TRUE(dev.ok()) << dev.status().to_string();
  ASSERT_TRUE((*dev)->home().ok());
  Result<RigDevice::StartedMove> m = (*dev)->start_move_to(50.0);  // 2.75 s simulated, ~140 ms real
  ASSERT_TRUE(m.ok()) << m.status().to_string();
  std::thread cable([this, bus_first] {
    std::this_thread::sleep_for(std::chrono::milliseconds(40));
    if (bus_first) {
      ASSERT_TRUE(usb_->remove().ok());
    }
    fw_->unplug();
    if (!bus_first) {
      ASSERT_TRUE(usb_->remove().ok());
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(150));
    ASSERT_TRUE(usb_->add().ok());
    fw_->replug();
  });
  Result<firmware::MoveReport> r = (*dev)->wait_for_move(*m);
  cable.join();
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), ErrorCode::kDisconnected);
  EXPECT_NE(r.status().message().find("reconnected: the stage is at"), std::string::npos) << r.status().message();
  EXPECT_GE((*dev)->stats().reconnects, 1u);
  EXPECT_GT(usb_->counters().enodev, 0u);
  EXPECT_FALSE((*dev)->last_status().moving);
  EXPECT_TRUE((*dev)->last_status().homed);
  EXPECT_LT((*dev)->last_status().position_deg, 50.0);
  Result<firmware::MoveReport> again = (*dev)->move_to(2.0);
  ASSERT_TRUE(again.ok()) << again.status().to_string();
}

INSTANTIATE_TEST_SUITE_P(CableOrder, UsbUmockdevUnplug, ::testing::Bool(),
                         [](const ::testing::TestParamInfo<bool>& info) {
                           return info.param ? std::string("BusRemovedFirst") : std::string("FirmwareUnpluggedFirst");
                         });

size_t open_descriptors() {
  size_t n = 0;
  for ([[maybe_unused]] const auto& entry : std::filesystem::directory_iterator("/proc/self/fd")) ++n;
  return n;
}

// Unplugged and replugged again and again, the host ends each cycle holding what it held before.
// Why: its reconnect loop used to open the vanished node while libusb's device list still showed
// it; each failed open left a socket (and a slot of libumockdev-preload's fd map, which aborts
// when full: 24 cycles under --gtest_repeat).
TEST_F(UsbUmockdev, RepeatedUnplugsLeaveNoDescriptorOpen) {
  Result<std::unique_ptr<RigDevice>> dev = open(reconnecting());
  ASSERT_TRUE(dev.ok()) << dev.status().to_string();
  ASSERT_TRUE((*dev)->home().ok());
  size_t after_first = 0;
  for (int cycle = 0; cycle < 6; ++cycle) {
    // 50 deg from wherever the last cut left the stage (~140 ms real), so that the cut at 40 ms
    // always lands mid-move.
    const double at = (*dev)->last_status().position_deg;
    Result<RigDevice::StartedMove> m = (*dev)->start_move_to(at < 0 ? at + 50.0 : at - 50.0);
    ASSERT_TRUE(m.ok()) << m.status().to_string();
    std::thread cable([this] {
      std::this_thread::sleep_for(std::chrono::milliseconds(40));
      ASSERT_TRUE(usb_->remove().ok());
      fw_->unplug();
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
      ASSERT_TRUE(usb_->add().ok());
      fw_->replug();
    });
    Result<firmware::MoveReport> r = (*dev)->wait_for_move(*m);
    cable.join();
    ASSERT_FALSE(r.ok()) << "cycle " << cycle;
    ASSERT_EQ(r.status().code(), ErrorCode::kDisconnected) << r.status().to_string();
    ASSERT_TRUE((*dev)->status().ok()) << "cycle " << cycle;
    if (cycle == 0) after_first = open_descriptors();
  }
  EXPECT_GE((*dev)->stats().reconnects, 6u);
  EXPECT_EQ(open_descriptors(), after_first);
}

TEST_F(UsbUmockdev, TheTrueAngleCanBeReadFromAnotherThreadDuringAMove) {
  // What the sim camera does: it samples the stage's true angle on its own thread while the
  // host moves the stage over USB (umockdev's thread runs the firmware).
  Result<std::unique_ptr<RigDevice>> dev = open();
  ASSERT_TRUE(dev.ok()) << dev.status().to_string();
  ASSERT_TRUE((*dev)->home().ok());
  std::atomic<bool> done{false};
  std::atomic<int> samples{0}, backwards{0};
  std::thread camera([&] {
    double last = fw_->true_mechanical_angle_deg();
    while (!done.load()) {
      const double now = fw_->true_mechanical_angle_deg();
      if (now < last - 1e-9) backwards.fetch_add(1);
      last = now;
      samples.fetch_add(1);
      std::this_thread::sleep_for(std::chrono::microseconds(200));
    }
  });
  Result<firmware::MoveReport> move = (*dev)->move_to(20.0);
  done = true;
  camera.join();
  ASSERT_TRUE(move.ok()) << move.status().to_string();
  EXPECT_GT(samples.load(), 10);
  EXPECT_EQ(backwards.load(), 0);  // a move in + never reads as turning back
  EXPECT_NEAR(fw_->true_mechanical_angle_deg(), 20.0 - 0.01, 1e-9);
}

}  // namespace
}  // namespace fro
