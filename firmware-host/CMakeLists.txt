# firmware-host/: the rig microcontroller's protocol (docs/protocol.md), RigDevice, and the libusb
# transport in usb/. umockdev is linked privately for usb/umockdev_device.cpp, the emulated bus that
# tests and benches run the real libusb path against.
fro_module(firmware_host DEPS fro::core PkgConfig::LIBUSB PRIVATE_DEPS PkgConfig::UMOCKDEV SUBDIRS usb)
