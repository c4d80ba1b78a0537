fro_module(sim DEPS fro::core)
