// firmware-host benchmarks (docs/BENCHMARKS.md, section firmware-host).
//   - the frame codec (encode + decode of a status reply);
//   - one GET_STATUS round trip through RigDevice: over the in-memory transport, and through the
//     real libusb path against the umockdev-emulated device (run the binary under
//     `umockdev-wrapper` for that one; it reports an error otherwise);
//   - the simulated time to home and to move 5 deg (counters sim_home_s, sim_move5_s: simulated
//     seconds from the stage model, not wall time).
#include <benchmark/benchmark.h>

#include "firmware-host/protocol.h"
#include "firmware-host/rig_device.h"
#include "firmware-host/usb/umockdev_device.h"
#include "sim/firmware/sim_firmware.h"

namespace {

using namespace fro;

void BM_FrameCodecStatusReply(benchmark::State& state) {
  const firmware::StatusReply reply{5000, 5000, firmware::kFlagHomed, 0, 3};
  for (auto _ : state) {
    const std::vector<uint8_t> bytes = firmware::encode_frame(firmware::encode_message(reply, 7));
    auto frame = firmware::decode_frame(bytes);
    auto message = firmware::decode_message(frame->frame);
    benchmark::DoNotOptimize(message);
  }
}
BENCHMARK(BM_FrameCodecStatusReply);

std::shared_ptr<sim::SimFirmware> make_firmware(std::shared_ptr<sim::SimClock> clock) {
  sim::SimFirmwareOptions o;
  o.clock = std::move(clock);
  o.stage.initial_angle_deg = 7.5;
  return *sim::SimFirmware::create(o);
}

void BM_StatusRoundTripInMemory(benchmark::State& state) {
  auto fw = make_firmware(std::make_shared<sim::ManualClock>());
  auto dev = firmware::RigDevice::open(std::make_unique<sim::SimTransport>(fw), sim::sim_device_options(fw));
  if (!dev.ok()) {
    state.SkipWithError(dev.status().to_string().c_str());
    return;
  }
  for (auto _ : state) {
    auto st = (*dev)->status();
    benchmark::DoNotOptimize(st);
  }
}
BENCHMARK(BM_StatusRoundTripInMemory);

void BM_StatusRoundTripUmockdevLibusb(benchmark::State& state) {
  if (!firmware::UmockdevUsbDevice::in_mock_environment()) {
    state.SkipWithError("not under umockdev-wrapper: run `TMPDIR=$(mktemp -d) umockdev-wrapper bench_firmware`");
    return;
  }
  auto fw = make_firmware(std::make_shared<sim::RealTimeClock>());
  auto usb = firmware::UmockdevUsbDevice::create(fw);
  if (!usb.ok()) {
    state.SkipWithError(usb.status().to_string().c_str());
    return;
  }
  firmware::DeviceRegistry registry;
  firmware::add_hardware_backends(registry);
  auto dev = registry.open("usb:1209:0001");
  if (!dev.ok()) {
    state.SkipWithError(dev.status().to_string().c_str());
    return;
  }
  for (auto _ : state) {
    auto st = (*dev)->status();
    if (!st.ok()) {
      state.SkipWithError(st.status().to_string().c_str());
      return;
    }
  }
  state.counters["retries"] = static_cast<double>((*dev)->stats().retries);
}
BENCHMARK(BM_StatusRoundTripUmockdevLibusb)->Unit(benchmark::kMicrosecond)->UseRealTime();

// Simulated seconds to home (from 7.5 deg: back off to -1 deg at 20 deg/s, approach at 10 deg/s,
// 80 deg/s^2) and to move 0 -> 5 deg; the wall time is what the whole exchange costs here.
void BM_SimHomeThenMove5Deg(benchmark::State& state) {
  double home_s = 0, move_s = 0;
  for (auto _ : state) {
    auto fw = make_firmware(std::make_shared<sim::ManualClock>());
    auto dev = firmware::RigDevice::open(std::make_unique<sim::SimTransport>(fw), sim::sim_device_options(fw));
    auto home = (*dev)->home();
    auto move = (*dev)->move_to(5.0);
    if (!home.ok() || !move.ok()) {
      state.SkipWithError("home or move failed");
      return;
    }
    home_s = home->duration_s;
    move_s = move->duration_s;
  }
  state.counters["sim_home_s"] = home_s;
  state.counters["sim_move5_s"] = move_s;
}
BENCHMARK(BM_SimHomeThenMove5Deg);

}  // namespace
