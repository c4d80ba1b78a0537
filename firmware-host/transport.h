// The byte pipe between RigDevice and the microcontroller: the seam that tests cut at. Backends:
// firmware-host/usb/ (libusb bulk endpoints) and sim/firmware/ (in memory, to the emulator).
#pragma once

#include <chrono>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "core/status.h"

namespace fro::firmware {

class Transport {
 public:
  virtual ~Transport() = default;
  // Sends one frame's bytes. Timeout when the device does not take them in time; Disconnected
  // when it has gone away.
  virtual Status write(std::span<const uint8_t> bytes, std::chrono::milliseconds timeout) = 0;
  // Whatever the device sent next (one bulk transfer: part of a frame, a frame, or several).
  // Timeout when nothing came within `timeout`; Disconnected when the device has gone away.
  virtual Result<std::vector<uint8_t>> read(std::chrono::milliseconds timeout) = 0;
  // Drops the old connection and opens the device again (after an unplug). NotFound while the
  // device is still absent.
  virtual Status reopen() = 0;
  // "usb:1209:0001 bus 1 device 2", "sim:"; for messages.
  virtual std::string description() const = 0;
};

}  // namespace fro::firmware
