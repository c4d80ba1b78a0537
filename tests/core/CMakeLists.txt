fro_test(core LIBS fro::core)
