fro_module(display DEPS fro::core)
