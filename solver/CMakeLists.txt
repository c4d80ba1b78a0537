fro_module(solver DEPS fro::core)
