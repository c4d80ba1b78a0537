// frod's controller and rig binding with the stage on the REAL USB path: "usb:1209:0001" opened
// through libusb against a umockdev-emulated device whose far end is the simulated firmware
// (firmware-host/usb/umockdev_device.h; ../shared/design/stand-ins.md). The USB device vanishes:
// frod enters the fault state, naming the stage; it comes back: frod recovers to idle and the stage
// answers again. Run under umockdev-wrapper (tests/daemon/CMakeLists.txt does); elsewhere the test
// skips, saying why.
#include <chrono>
#include <mutex>
#include <thread>

#include <gtest/gtest.h>

#include "daemon/controller.h"
#include "daemon/rig_workbench.h"
#include "firmware-host/usb/umockdev_device.h"
#include "rig/config.h"
#include "sim/firmware/sim_clock.h"
#include "sim/firmware/sim_firmware.h"

namespace fro::daemon {
namespace {

using namespace std::chrono_literals;

bool wait_for_state(const Controller& c, State want, std::chrono::milliseconds timeout) {
  const auto end = std::chrono::steady_clock::now() + timeout;
  while (std::chrono::steady_clock::now() < end) {
    if (c.state() == want) return true;
    std::this_thread::sleep_for(10ms);
  }
  return false;
}

TEST(FrodUsbStage, TheUsbDeviceVanishingMeansFaultAndItsReturnRecovery) {
  if (!firmware::UmockdevUsbDevice::in_mock_environment())
    GTEST_SKIP() << "not running under umockdev-wrapper: the emulated USB stage needs it (ctest runs this suite as "
                    "daemon.usb_umockdev under the wrapper)";
  sim::SimFirmwareOptions fo;
  fo.clock = std::make_shared<sim::RealTimeClock>(20.0);  // homing in a fraction of a second
  fo.serial = "FRO-USB-0010";
  Result<std::shared_ptr<sim::SimFirmware>> fw = sim::SimFirmware::create(fo);
  ASSERT_TRUE(fw.ok()) << fw.status().to_string();
  Result<std::unique_ptr<firmware::UmockdevUsbDevice>> usb = firmware::UmockdevUsbDevice::create(*fw);
  ASSERT_TRUE(usb.ok()) << usb.status().to_string();

  rig::RigConfig config = rig::default_config();
  config.stage.uri = "usb:1209:0001";
  config.calibration_file.clear();
  Result<std::unique_ptr<RigWorkbench>> bench = RigWorkbench::create(config);
  ASSERT_TRUE(bench.ok()) << bench.status().to_string();

  std::mutex events_mutex;
  std::vector<nlohmann::json> events;
  ControllerOptions options;
  options.monitor_period = 10ms;
  options.health_period = 20ms;
  Controller controller(
      std::move(*bench),
      [&](const std::string&, nlohmann::json e, std::optional<ClientId>) {
        std::lock_guard lock(events_mutex);
        events.push_back(std::move(e));
      },
      options);
  Session session{1, false, true, {}};
  auto call = [&](const nlohmann::json& body) {
    Request r;
    r.cmd = body["cmd"];
    r.body = body;
    return controller.handle(session, r);
  };
  ASSERT_EQ(controller.state(), State::kIdle);
  nlohmann::json stage = call({{"cmd", "stage"}, {"action", "status"}});
  ASSERT_EQ(stage["class"], "STAGE") << stage.dump();
  EXPECT_TRUE(stage["homed"].get<bool>()) << stage.dump();

  // The cable comes out: the firmware stops answering and the node leaves the bus.
  (*fw)->unplug();
  ASSERT_TRUE((*usb)->remove().ok());
  ASSERT_TRUE(wait_for_state(controller, State::kFault, 10s)) << call({{"cmd", "status"}}).dump();
  nlohmann::json status = call({{"cmd", "status"}});
  EXPECT_NE(status["detail"].get<std::string>().find("stage"), std::string::npos) << status.dump();
  nlohmann::json refused = call({{"cmd", "calibrate_color"}});
  EXPECT_EQ(refused["class"], "ERROR") << refused.dump();

  // And back in: frod reopens the device and returns to idle.
  ASSERT_TRUE((*usb)->add().ok());
  (*fw)->replug();
  ASSERT_TRUE(wait_for_state(controller, State::kIdle, 15s)) << call({{"cmd", "status"}}).dump();
  stage = call({{"cmd", "stage"}, {"action", "status"}});
  EXPECT_EQ(stage["class"], "STAGE") << stage.dump();
  EXPECT_EQ(call({{"cmd", "status"}})["faults"]["recoveries"], 1);
  std::lock_guard lock(events_mutex);
  bool fault = false, recovered = false;
  for (const auto& e : events) {
    fault = fault || e["class"] == "FAULT";
    recovered = recovered || e["class"] == "RECOVERED";
  }
  EXPECT_TRUE(fault);
  EXPECT_TRUE(recovered);
  controller.shutdown();
}

}  // namespace
}  // namespace fro::daemon
