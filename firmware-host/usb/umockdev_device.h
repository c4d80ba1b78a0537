// A USB bulk device emulated with umockdev (../shared/design/stand-ins.md), so the REAL libusb
// path (UsbTransport) runs without hardware: a /dev/bus/usb node and its sysfs entry are made in
// a umockdev testbed, and an ioctl handler on umockdev's own thread answers usbfs
// (SUBMITURB, REAPURBNDELAY, DISCARDURB, GET_CAPABILITIES) by handing bulk OUT data to a
// BulkDeviceModel and filling bulk IN transfers from it.
//
// Only works in a process started under `umockdev-wrapper` (LD_PRELOAD of libumockdev-preload);
// create() says Unsupported elsewhere, so tests can skip with the reason. Tests and benches use
// it; nothing in the production path does.
#pragma once

#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "core/status.h"

namespace fro::firmware {

// The device side (the sim's firmware plays it). Called on umockdev's thread: must be thread-safe.
class BulkDeviceModel {
 public:
  virtual ~BulkDeviceModel() = default;
  // Bytes the host sent on the bulk OUT endpoint.
  virtual void on_bulk_out(std::span<const uint8_t> bytes) = 0;
  // Bytes for one bulk IN transfer of at most `max_bytes`; empty while nothing is ready.
  virtual std::vector<uint8_t> take_bulk_in(size_t max_bytes) = 0;
  // False while "unplugged": every usbfs call then fails with ENODEV.
  virtual bool plugged() const = 0;
};

struct UmockdevDeviceOptions {
  uint16_t vendor_id = 0x1209;
  uint16_t product_id = 0x0001;
  int bus = 1;
  int device = 2;
};

class UmockdevUsbDevice {
 public:
  // True when this process runs under umockdev-wrapper. Makes the testbed first (umockdev caches
  // the answer of umockdev_in_mock_environment() at its first call).
  static bool in_mock_environment();
  static Result<std::unique_ptr<UmockdevUsbDevice>> create(std::shared_ptr<BulkDeviceModel> model,
                                                           UmockdevDeviceOptions options = {});
  ~UmockdevUsbDevice();
  UmockdevUsbDevice(const UmockdevUsbDevice&) = delete;
  UmockdevUsbDevice& operator=(const UmockdevUsbDevice&) = delete;

  // Removes the device from the bus (enumeration no longer finds it) / puts it back. Pair with
  // the model's own plugged() so in-flight transfers fail with ENODEV.
  Status remove();
  Status add();
  std::string devnode() const;

  struct Counters {
    uint64_t submitted = 0, reaped = 0, discarded = 0, enodev = 0;
  };
  Counters counters() const;

  struct Impl;

 private:
  explicit UmockdevUsbDevice(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace fro::firmware
