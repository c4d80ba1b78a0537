#include "firmware-host/usb/usb_transport.h"

#include <libusb.h>

#include <unistd.h>

#include <cstdio>
#include <cstring>

#include "firmware-host/protocol.h"
#include "firmware-host/rig_device.h"

namespace fro::firmware {
namespace {

std::string vid_pid_text(uint16_t vid, uint16_t pid) {
  char text[16];
  std::snprintf(text, sizeof text, "%04x:%04x", vid, pid);
  return text;
}

// libusb's error in our codes: a vanished device is Disconnected, a deadline Timeout.
Status usb_status(int rc, const std::string& what) {
  const std::string text = what + ": " + libusb_error_name(rc);
  switch (rc) {
    case LIBUSB_ERROR_TIMEOUT: return Timeout(text);
    case LIBUSB_ERROR_NO_DEVICE: return Disconnected(text);
    case LIBUSB_ERROR_NOT_FOUND: return NotFound(text);
    case LIBUSB_ERROR_ACCESS: return IoError(text + " (no permission on the device node: udev rule?)");
    case LIBUSB_ERROR_BUSY: return IoError(text + " (another program holds the interface)");
    default: return IoError(text);
  }
}

Result<uint16_t> parse_hex16(const std::string& text, const char* what) {
  if (text.empty() || text.size() > 4) return InvalidArgument(std::string("usb address: ") + what + " '" + text + "' is not 1-4 hex digits");
  uint32_t v = 0;
  for (char c : text) {
    int d;
    if (c >= '0' && c <= '9') d = c - '0';
    else if (c >= 'a' && c <= 'f') d = c - 'a' + 10;
    else if (c >= 'A' && c <= 'F') d = c - 'A' + 10;
    else return InvalidArgument(std::string("usb address: ") + what + " '" + text + "' is not hex");
    v = v * 16 + static_cast<uint32_t>(d);
  }
  return static_cast<uint16_t>(v);
}

// Whether the device's usbfs node (/dev/bus/usb/BBB/DDD) is known to be gone: /dev/bus/usb exists
// and the node does not. Why: libusb's device list lags an unplug's hotplug event by some
// milliseconds, and a reconnect loop that opens the vanished node there gets only ENOENT; under
// umockdev each such failed open also leaks a socket and a slot of libumockdev-preload's fd map
// (it aborts after about 50), and can hit a listener being torn down (it exits).
bool usbfs_node_gone(libusb_device* dev) {
  if (access("/dev/bus/usb", F_OK) != 0) return false;  // no usbfs tree here: let libusb decide
  char path[64];
  std::snprintf(path, sizeof path, "/dev/bus/usb/%03u/%03u", static_cast<unsigned>(libusb_get_bus_number(dev)),
                static_cast<unsigned>(libusb_get_device_address(dev)));
  return access(path, F_OK) != 0;
}

}  // namespace

Result<UsbDeviceAddress> parse_usb_address(const std::string& text) {
  UsbDeviceAddress a;
  if (text.empty()) return a;  // "usb:" alone: the default VID:PID
  const auto c1 = text.find(':');
  if (c1 == std::string::npos)
    return InvalidArgument("usb address '" + text + "': expected VID:PID or VID:PID:SERIAL in hex, e.g. 1209:0001");
  const auto c2 = text.find(':', c1 + 1);
  FRO_ASSIGN_OR_RETURN(a.vendor_id, parse_hex16(text.substr(0, c1), "vendor id"));
  FRO_ASSIGN_OR_RETURN(a.product_id, parse_hex16(text.substr(c1 + 1, c2 == std::string::npos ? std::string::npos : c2 - c1 - 1),
                                                 "product id"));
  if (c2 != std::string::npos) {
    a.serial = text.substr(c2 + 1);
    if (a.serial.empty()) return InvalidArgument("usb address '" + text + "': empty serial after the second ':'");
  }
  return a;
}

UsbTransport::UsbTransport(UsbDeviceAddress address) : address_(std::move(address)) {}

UsbTransport::~UsbTransport() {
  disconnect();
  if (context_) libusb_exit(context_);
}

Result<std::unique_ptr<UsbTransport>> UsbTransport::open(const UsbDeviceAddress& address) {
  std::unique_ptr<UsbTransport> t(new UsbTransport(address));
  const int rc = libusb_init(&t->context_);
  if (rc != 0) {
    t->context_ = nullptr;
    return usb_status(rc, "libusb_init");
  }
  FRO_RETURN_IF_ERROR(t->connect());
  return t;
}

Status UsbTransport::connect() {
  disconnect();
  libusb_device** list = nullptr;
  const ssize_t n = libusb_get_device_list(context_, &list);
  if (n < 0) return usb_status(static_cast<int>(n), "libusb_get_device_list");
  Status result = NotFound("no USB device " + vid_pid_text(address_.vendor_id, address_.product_id) +
                           (address_.serial.empty() ? "" : " with serial '" + address_.serial + "'") + " (of " +
                           std::to_string(n) + " on the bus)");
  for (ssize_t i = 0; i < n; ++i) {
    libusb_device_descriptor desc{};
    if (libusb_get_device_descriptor(list[i], &desc) != 0) continue;
    if (desc.idVendor != address_.vendor_id || desc.idProduct != address_.product_id) continue;
    if (usbfs_node_gone(list[i])) {
      result = Disconnected("open " + vid_pid_text(desc.idVendor, desc.idProduct) + ": its device node is gone (unplugged)");
      continue;
    }
    libusb_device_handle* h = nullptr;
    int rc = libusb_open(list[i], &h);
    if (rc != 0) {
      result = usb_status(rc, "open " + vid_pid_text(desc.idVendor, desc.idProduct));
      continue;
    }
    if (!address_.serial.empty()) {
      unsigned char serial[128] = {};
      const int len = desc.iSerialNumber ? libusb_get_string_descriptor_ascii(h, desc.iSerialNumber, serial, sizeof serial - 1) : 0;
      if (len <= 0 || address_.serial != reinterpret_cast<const char*>(serial)) {
        libusb_close(h);
        continue;
      }
    }
    // A kernel driver would not bind a vendor-class interface; detach one anyway if it did.
    libusb_set_auto_detach_kernel_driver(h, 1);
    rc = libusb_claim_interface(h, address_.interface_number);
    if (rc != 0) {
      result = usb_status(rc, "claim interface " + std::to_string(address_.interface_number) + " of " +
                                  vid_pid_text(desc.idVendor, desc.idProduct));
      libusb_close(h);
      continue;
    }
    handle_ = h;
    bus_ = libusb_get_bus_number(list[i]);
    device_ = libusb_get_device_address(list[i]);
    result = Status::Ok();
    break;
  }
  libusb_free_device_list(list, 1);
  return result;
}

void UsbTransport::disconnect() {
  if (!handle_) return;
  libusb_release_interface(handle_, address_.interface_number);  // fails harmlessly after an unplug
  libusb_close(handle_);
  handle_ = nullptr;
}

Status UsbTransport::write(std::span<const uint8_t> bytes, std::chrono::milliseconds timeout) {
  if (!handle_) return Disconnected(description() + ": not connected");
  int sent = 0;
  // libusb takes a non-const buffer for both directions; it does not write to an OUT buffer.
  const int rc = libusb_bulk_transfer(handle_, address_.endpoint_out, const_cast<uint8_t*>(bytes.data()),
                                      static_cast<int>(bytes.size()), &sent, static_cast<unsigned>(timeout.count()));
  if (rc != 0) return usb_status(rc, description() + ": bulk OUT");
  if (static_cast<size_t>(sent) != bytes.size())
    return IoError(description() + ": bulk OUT took " + std::to_string(sent) + " of " + std::to_string(bytes.size()) + " bytes");
  return Status::Ok();
}

Result<std::vector<uint8_t>> UsbTransport::read(std::chrono::milliseconds timeout) {
  if (!handle_) return Disconnected(description() + ": not connected");
  // One transfer of up to 512 bytes: a whole frame (at most kMaxFrameSize) fits, so no frame
  // is ever split by a short buffer.
  std::vector<uint8_t> buffer(512);
  static_assert(kMaxFrameSize <= 512);
  int got = 0;
  const int rc = libusb_bulk_transfer(handle_, address_.endpoint_in, buffer.data(), static_cast<int>(buffer.size()), &got,
                                      static_cast<unsigned>(std::max<int64_t>(1, timeout.count())));
  if (rc != 0 && !(rc == LIBUSB_ERROR_TIMEOUT && got > 0)) return usb_status(rc, description() + ": bulk IN");
  buffer.resize(static_cast<size_t>(got));
  return buffer;
}

Status UsbTransport::reopen() { return connect(); }

std::string UsbTransport::description() const {
  std::string text = "usb:" + vid_pid_text(address_.vendor_id, address_.product_id);
  if (!address_.serial.empty()) text += ":" + address_.serial;
  if (handle_) text += " (bus " + std::to_string(bus_) + " device " + std::to_string(device_) + ")";
  return text;
}

void add_hardware_backends(DeviceRegistry& registry) {
  registry.add("usb", [](const std::string& rest, const RigDeviceOptions& options) -> Result<std::unique_ptr<RigDevice>> {
    FRO_ASSIGN_OR_RETURN(UsbDeviceAddress address, parse_usb_address(rest));
    FRO_ASSIGN_OR_RETURN(std::unique_ptr<UsbTransport> transport, UsbTransport::open(address));
    return RigDevice::open(std::move(transport), options);
  });
}

}  // namespace fro::firmware
