// The rig microcontroller over libusb: a vendor-class interface with one bulk OUT and one bulk IN
// endpoint (docs/protocol.md). Reopens after an unplug by finding the device again by VID:PID
// (and serial, when given).
#pragma once

#include <cstdint>
#include <memory>
#include <string>

#include "firmware-host/transport.h"

struct libusb_context;
struct libusb_device_handle;

namespace fro::firmware {

inline constexpr uint16_t kDefaultVendorId = 0x1209;  // pid.codes
inline constexpr uint16_t kDefaultProductId = 0x0001;

struct UsbDeviceAddress {
  uint16_t vendor_id = kDefaultVendorId;
  uint16_t product_id = kDefaultProductId;
  std::string serial;  // empty: the first device with the VID:PID
  int interface_number = 0;
  uint8_t endpoint_out = 0x01;
  uint8_t endpoint_in = 0x81;
};

// "1209:0001", "1209:0001:SERIAL" (hex VID and PID, the part of a "usb:" URI after the scheme).
Result<UsbDeviceAddress> parse_usb_address(const std::string& text);

class UsbTransport final : public Transport {
 public:
  static Result<std::unique_ptr<UsbTransport>> open(const UsbDeviceAddress& address);
  ~UsbTransport() override;

  Status write(std::span<const uint8_t> bytes, std::chrono::milliseconds timeout) override;
  Result<std::vector<uint8_t>> read(std::chrono::milliseconds timeout) override;
  Status reopen() override;
  std::string description() const override;

 private:
  explicit UsbTransport(UsbDeviceAddress address);
  Status connect();
  void disconnect();

  UsbDeviceAddress address_;
  libusb_context* context_ = nullptr;
  libusb_device_handle* handle_ = nullptr;
  int bus_ = 0, device_ = 0;
};

}  // namespace fro::firmware
