fro_test(optics LIBS fro::optics)
