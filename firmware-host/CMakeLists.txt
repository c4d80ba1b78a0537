fro_module(firmware_host DEPS fro::core)
