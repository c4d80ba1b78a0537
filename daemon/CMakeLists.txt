fro_module(daemon DEPS fro::core)
