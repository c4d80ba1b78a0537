# The rig config parser and the assembly of the simulated rig from it.
fro_test(rig LIBS fro::rig)
