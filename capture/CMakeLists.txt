fro_module(capture DEPS fro::core)
