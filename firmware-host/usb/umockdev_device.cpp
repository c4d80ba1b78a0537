#include "firmware-host/usb/umockdev_device.h"

#include <sys/ioctl.h>
#include <linux/usbdevice_fs.h>
#include <umockdev.h>

#include <cerrno>
#include <cstddef>
#include <cstdio>
#include <cstring>
#include <deque>
#include <mutex>
#include <set>

namespace fro::firmware {
namespace {

std::string hex(const std::vector<uint8_t>& bytes) {
  std::string out;
  char two[3];
  for (uint8_t b : bytes) {
    std::snprintf(two, sizeof two, "%02X", b);  // umockdev refuses lowercase hex
    out += two;
  }
  return out;
}

// Device descriptor + one configuration: interface 0, vendor class, bulk OUT 0x01 and IN 0x81 of
// 512 bytes (high speed).
std::vector<uint8_t> descriptors(uint16_t vid, uint16_t pid) {
  return {
      // device
      0x12, 0x01, 0x00, 0x02, 0x00, 0x00, 0x00, 0x40, static_cast<uint8_t>(vid), static_cast<uint8_t>(vid >> 8),
      static_cast<uint8_t>(pid), static_cast<uint8_t>(pid >> 8), 0x00, 0x01, 0x01, 0x02, 0x03, 0x01,
      // configuration: total length 32, 1 interface, value 1, bus powered, 100 mA
      0x09, 0x02, 0x20, 0x00, 0x01, 0x01, 0x00, 0x80, 0x32,
      // interface 0, alt 0, 2 endpoints, class 0xff (vendor)
      0x09, 0x04, 0x00, 0x00, 0x02, 0xff, 0x00, 0x00, 0x00,
      // bulk OUT 0x01, 512
      0x07, 0x05, 0x01, 0x02, 0x00, 0x02, 0x00,
      // bulk IN 0x81, 512
      0x07, 0x05, 0x81, 0x02, 0x00, 0x02, 0x00,
  };
}

struct QueuedUrb {
  UMockdevIoctlData* urb = nullptr;     // owned ref
  UMockdevIoctlData* buffer = nullptr;  // owned ref (may be null for a zero-length transfer)
  const UMockdevIoctlClient* owner = nullptr;  // the connection (fd) that submitted it
};

void release(QueuedUrb& q) {
  if (q.buffer) umockdev_ioctl_data_unref(q.buffer);
  if (q.urb) umockdev_ioctl_data_unref(q.urb);
  q = {};
}

}  // namespace

struct UmockdevUsbDevice::Impl {
  std::shared_ptr<BulkDeviceModel> model;
  UmockdevDeviceOptions options;
  UMockdevTestbed* testbed = nullptr;
  UMockdevIoctlBase* handler = nullptr;
  std::string syspath, devnode, description;
  bool present = false;
  // The ioctl handler is attached once and stays until the end, through every remove() and add():
  // libumockdev-preload connects to a node's ioctl socket on every open of the path, even one that
  // fails because the node is gone, and exits when that socket exists but refuses. A listener
  // torn down on remove() (and made again on add()) gave it that moment.
  bool attached = false;

  mutable std::mutex mutex;  // the queues: umockdev's thread and the owner's
  std::deque<QueuedUrb> completed;  // OUT transfers done, waiting to be reaped
  std::deque<QueuedUrb> pending_in;  // IN transfers waiting for device data
  std::deque<QueuedUrb> discarded;
  // Connections (open fds) of the device as it was before remove(): like the kernel, every call
  // on them fails with ENODEV, except that the URBs they had in flight (orphaned) are reaped with
  // -ENODEV. Dropping those URBs instead would leave libusb waiting for them forever.
  std::set<const UMockdevIoctlClient*> live_clients, stale_clients;
  std::deque<QueuedUrb> orphaned;
  Counters counters;

  ~Impl() {
    if (testbed && present) umockdev_testbed_remove_device(testbed, syspath.c_str());
    if (testbed && attached) umockdev_testbed_detach_ioctl(testbed, devnode.c_str(), nullptr);
    std::lock_guard lock(mutex);
    for (auto* q : {&completed, &pending_in, &discarded, &orphaned})
      for (auto& u : *q) release(u);
    // The testbed first: it owns the thread that calls the handler.
    if (testbed) g_object_unref(testbed);
    if (handler) g_object_unref(handler);
  }

  // Writes status and actual_length into the client's urb.
  static void finish_urb(QueuedUrb& q, int status, int actual_length) {
    usbdevfs_urb copy;
    std::memcpy(&copy, q.urb->data, sizeof copy);
    copy.status = status;
    copy.actual_length = actual_length;
    umockdev_ioctl_data_update(q.urb, 0, reinterpret_cast<guint8*>(&copy), sizeof copy);
  }

  gboolean handle(UMockdevIoctlClient* client) {
    const gulong request = umockdev_ioctl_client_get_request(client);
    UMockdevIoctlData* arg = umockdev_ioctl_client_get_arg(client);
    std::lock_guard lock(mutex);
    if (stale_clients.count(client)) return handle_stale(client, request, arg);
    const bool ours = request == USBDEVFS_SUBMITURB || request == USBDEVFS_REAPURBNDELAY || request == USBDEVFS_REAPURB ||
                      request == USBDEVFS_DISCARDURB || request == USBDEVFS_GET_CAPABILITIES;
    if (!model->plugged() && (ours || request == USBDEVFS_CLAIMINTERFACE)) {
      // Unplugged: the kernel fails every call on the old fd with ENODEV, but lets the URBs it
      // held be reaped (with -ENODEV) so libusb can clean up.
      if ((request == USBDEVFS_REAPURBNDELAY || request == USBDEVFS_REAPURB) && !(completed.empty() && pending_in.empty() && discarded.empty())) {
        std::deque<QueuedUrb>& from = !discarded.empty() ? discarded : !completed.empty() ? completed : pending_in;
        QueuedUrb q = from.front();
        from.pop_front();
        finish_urb(q, -ENODEV, 0);
        return reap(client, arg, q);
      }
      ++counters.enodev;
      umockdev_ioctl_client_complete(client, -1, ENODEV);
      return TRUE;
    }
    switch (request) {
      case USBDEVFS_GET_CAPABILITIES: {
        UMockdevIoctlData* data = umockdev_ioctl_data_resolve(arg, 0, sizeof(uint32_t), nullptr);
        if (!data) return FALSE;
        uint32_t caps = USBDEVFS_CAP_BULK_CONTINUATION | USBDEVFS_CAP_NO_PACKET_SIZE_LIM | USBDEVFS_CAP_REAP_AFTER_DISCONNECT |
                        USBDEVFS_CAP_ZERO_PACKET;
        umockdev_ioctl_data_update(data, 0, reinterpret_cast<guint8*>(&caps), sizeof caps);
        umockdev_ioctl_data_unref(data);
        umockdev_ioctl_client_complete(client, 0, 0);
        return TRUE;
      }
      case USBDEVFS_SUBMITURB: {
        QueuedUrb q;
        q.owner = client;
        q.urb = umockdev_ioctl_data_resolve(arg, 0, sizeof(usbdevfs_urb), nullptr);
        if (!q.urb) return FALSE;
        usbdevfs_urb urb;
        std::memcpy(&urb, q.urb->data, sizeof urb);
        if (urb.type != USBDEVFS_URB_TYPE_BULK) {
          release(q);
          umockdev_ioctl_client_complete(client, -1, EINVAL);  // this device has bulk endpoints only
          return TRUE;
        }
        if (urb.buffer_length > 0) {
          q.buffer = umockdev_ioctl_data_resolve(q.urb, offsetof(usbdevfs_urb, buffer), static_cast<gsize>(urb.buffer_length), nullptr);
          if (!q.buffer) {
            release(q);
            return FALSE;
          }
        }
        ++counters.submitted;
        if ((urb.endpoint & 0x80) == 0) {
          const size_t n = static_cast<size_t>(urb.buffer_length);
          model->on_bulk_out(std::span<const uint8_t>(q.buffer ? q.buffer->data : nullptr, q.buffer ? n : 0));
          finish_urb(q, 0, urb.buffer_length);
          completed.push_back(q);
        } else {
          pending_in.push_back(q);
        }
        umockdev_ioctl_client_complete(client, 0, 0);
        return TRUE;
      }
      case USBDEVFS_REAPURB:
      case USBDEVFS_REAPURBNDELAY: {
        QueuedUrb q;
        if (!discarded.empty()) {
          q = discarded.front();
          discarded.pop_front();
          finish_urb(q, -ENOENT, 0);
        } else if (!completed.empty()) {
          q = completed.front();
          completed.pop_front();
        } else if (!pending_in.empty()) {
          QueuedUrb& head = pending_in.front();
          const size_t room = head.buffer ? static_cast<size_t>(head.buffer->data_len) : 0;
          std::vector<uint8_t> bytes = model->take_bulk_in(room);
          if (bytes.empty()) {
            umockdev_ioctl_client_complete(client, -1, EAGAIN);
            return TRUE;
          }
          q = head;
          pending_in.pop_front();
          umockdev_ioctl_data_update(q.buffer, 0, bytes.data(), static_cast<gint>(bytes.size()));
          finish_urb(q, 0, static_cast<int>(bytes.size()));
        } else {
          umockdev_ioctl_client_complete(client, -1, EAGAIN);
          return TRUE;
        }
        return reap(client, arg, q);
      }
      case USBDEVFS_DISCARDURB: {
        // The argument is the urb's address itself.
        const gulong address = *reinterpret_cast<const gulong*>(arg->data);
        for (auto it = pending_in.begin(); it != pending_in.end(); ++it) {
          if (it->urb->client_addr == address) {
            discarded.push_back(*it);
            pending_in.erase(it);
            ++counters.discarded;
            umockdev_ioctl_client_complete(client, 0, 0);
            return TRUE;
          }
        }
        umockdev_ioctl_client_complete(client, -1, EINVAL);
        return TRUE;
      }
      case USBDEVFS_DISCONNECT_CLAIM:
        // libusb's claim with auto-detach: no kernel driver is bound to a vendor interface here.
        umockdev_ioctl_client_complete(client, 0, 0);
        return TRUE;
      default:
        return FALSE;  // umockdev's defaults: claim, release, ...
    }
  }

  // A call on an fd opened before the last remove(): the kernel's answer for a vanished device.
  gboolean handle_stale(UMockdevIoctlClient* client, gulong request, UMockdevIoctlData* arg) {
    if (request == USBDEVFS_REAPURBNDELAY || request == USBDEVFS_REAPURB) {
      for (auto it = orphaned.begin(); it != orphaned.end(); ++it) {
        if (it->owner != client) continue;
        QueuedUrb q = *it;
        orphaned.erase(it);
        finish_urb(q, -ENODEV, 0);
        return reap(client, arg, q);
      }
    }
    ++counters.enodev;
    umockdev_ioctl_client_complete(client, -1, ENODEV);
    return TRUE;
  }

  // Hands `q` back through the reap ioctl's pointer argument; its data flushes to the client.
  gboolean reap(UMockdevIoctlClient* client, UMockdevIoctlData* arg, QueuedUrb& q) {
    UMockdevIoctlData* ptr = umockdev_ioctl_data_resolve(arg, 0, sizeof(void*), nullptr);
    if (!ptr) {
      release(q);
      return FALSE;
    }
    umockdev_ioctl_data_set_ptr(ptr, 0, q.urb);
    umockdev_ioctl_data_unref(ptr);
    ++counters.reaped;
    umockdev_ioctl_client_complete(client, 0, 0);
    release(q);  // the reap's data now holds its own references
    return TRUE;
  }

  Status add_device() {
    char busdev[32];
    std::snprintf(busdev, sizeof busdev, "%03d/%03d", options.bus, options.device);
    devnode = std::string("/dev/bus/usb/") + busdev;
    syspath = "/sys/devices/pci0000:00/0000:00:14.0/usb" + std::to_string(options.bus) + "/" + std::to_string(options.bus) + "-1";
    const std::string desc = hex(descriptors(options.vendor_id, options.product_id));
    char product[32];
    std::snprintf(product, sizeof product, "%x/%x/100", options.vendor_id, options.product_id);
    const std::string text = "P: " + syspath.substr(4) + "\n" +  // umockdev wants the path below /sys
                             "N: bus/usb/" + busdev + "=" + desc + "\n" + "E: DEVNAME=" + devnode + "\n" +
                             "E: DEVTYPE=usb_device\nE: SUBSYSTEM=usb\n" + "E: BUSNUM=" + std::string(busdev, 3) + "\n" +
                             "E: DEVNUM=" + std::string(busdev + 4, 3) + "\n" + "E: MAJOR=189\nE: MINOR=" +
                             std::to_string((options.bus - 1) * 128 + options.device - 1) + "\n" + "E: PRODUCT=" + product + "\n" +
                             "A: busnum=" + std::to_string(options.bus) + "\\n\n" + "A: devnum=" + std::to_string(options.device) +
                             "\\n\n" + "A: speed=480\\n\n" + "A: bConfigurationValue=1\\n\n" + "A: dev=189:" +
                             std::to_string((options.bus - 1) * 128 + options.device - 1) + "\\n\n" + "H: descriptors=" + desc + "\n";
    GError* error = nullptr;
    if (!umockdev_testbed_add_from_string(testbed, text.c_str(), &error)) {
      Status s = IoError(std::string("umockdev: adding the device failed: ") + (error ? error->message : "unknown error"));
      if (error) g_error_free(error);
      return s;
    }
    if (!attached && !umockdev_testbed_attach_ioctl(testbed, devnode.c_str(), handler, &error)) {
      Status s = IoError(std::string("umockdev: attaching the ioctl handler to ") + devnode + " failed: " +
                         (error ? error->message : "unknown error"));
      if (error) g_error_free(error);
      umockdev_testbed_remove_device(testbed, syspath.c_str());
      return s;
    }
    attached = true;
    present = true;
    return Status::Ok();
  }
};

namespace {
gboolean on_handle_ioctl(UMockdevIoctlBase*, UMockdevIoctlClient* client, gpointer user_data) {
  return static_cast<UmockdevUsbDevice::Impl*>(user_data)->handle(client);
}
void on_client_connected(UMockdevIoctlBase*, UMockdevIoctlClient* client, gpointer user_data) {
  auto* impl = static_cast<UmockdevUsbDevice::Impl*>(user_data);
  std::lock_guard lock(impl->mutex);
  impl->stale_clients.erase(client);  // a new connection, even where an old one's memory was reused
  impl->live_clients.insert(client);
}
void on_client_vanished(UMockdevIoctlBase*, UMockdevIoctlClient* client, gpointer user_data) {
  auto* impl = static_cast<UmockdevUsbDevice::Impl*>(user_data);
  std::lock_guard lock(impl->mutex);
  impl->live_clients.erase(client);
  impl->stale_clients.erase(client);
  // Its fd is closed: the URBs it never reaped die with it (their memory is the client's).
  std::erase_if(impl->orphaned, [&](QueuedUrb& q) {
    if (q.owner != client) return false;
    release(q);
    return true;
  });
}
}  // namespace

bool UmockdevUsbDevice::in_mock_environment() {
  static const bool answer = [] {
    UMockdevTestbed* tb = umockdev_testbed_new();
    const bool in = umockdev_in_mock_environment();
    g_object_unref(tb);
    return in;
  }();
  return answer;
}

Result<std::unique_ptr<UmockdevUsbDevice>> UmockdevUsbDevice::create(std::shared_ptr<BulkDeviceModel> model,
                                                                     UmockdevDeviceOptions options) {
  if (!model) return InvalidArgument("UmockdevUsbDevice: no device model");
  if (!in_mock_environment())
    return Unsupported("not running under umockdev-wrapper (libumockdev-preload is not loaded): no emulated USB bus");
  auto impl = std::make_unique<Impl>();
  impl->model = std::move(model);
  impl->options = options;
  impl->testbed = umockdev_testbed_new();
  impl->handler = umockdev_ioctl_base_new();
  g_signal_connect(impl->handler, "handle-ioctl", G_CALLBACK(on_handle_ioctl), impl.get());
  g_signal_connect(impl->handler, "client-connected", G_CALLBACK(on_client_connected), impl.get());
  g_signal_connect(impl->handler, "client-vanished", G_CALLBACK(on_client_vanished), impl.get());
  FRO_RETURN_IF_ERROR(impl->add_device());
  return std::unique_ptr<UmockdevUsbDevice>(new UmockdevUsbDevice(std::move(impl)));
}

UmockdevUsbDevice::UmockdevUsbDevice(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
UmockdevUsbDevice::~UmockdevUsbDevice() = default;

Status UmockdevUsbDevice::remove() {
  if (!impl_->present) return Status::Ok();
  umockdev_testbed_remove_device(impl_->testbed, impl_->syspath.c_str());  // the handler stays attached (Impl::attached)
  impl_->present = false;
  std::lock_guard lock(impl_->mutex);
  // The fds open now belong to the removed device; their URBs stay theirs, to be reaped.
  impl_->stale_clients.insert(impl_->live_clients.begin(), impl_->live_clients.end());
  impl_->live_clients.clear();
  for (auto* q : {&impl_->discarded, &impl_->completed, &impl_->pending_in}) {
    for (auto& u : *q) impl_->orphaned.push_back(u);
    q->clear();
  }
  return Status::Ok();
}

Status UmockdevUsbDevice::add() {
  if (impl_->present) return Status::Ok();
  return impl_->add_device();
}

std::string UmockdevUsbDevice::devnode() const { return impl_->devnode; }

UmockdevUsbDevice::Counters UmockdevUsbDevice::counters() const {
  std::lock_guard lock(impl_->mutex);
  return impl_->counters;
}

}  // namespace fro::firmware
