fro_test(solver LIBS fro::solver)
# The solver runs OpenMP loops: the TSan stage runs these too.
set_property(DIRECTORY APPEND PROPERTY TEST_LABELS threads)
