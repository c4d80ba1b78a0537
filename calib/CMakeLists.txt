fro_module(calib DEPS fro::core)
