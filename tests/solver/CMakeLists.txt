fro_test(solver LIBS fro::solver)
# The solver's OpenMP loops run serially below ~32k rows, so only the Parallel* tests (larger
# products, 1 and 2 threads) exercise them: one extra ctest entry carries the "threads" label for
# the TSan stage (discovered tests get their names only at test time).
add_test(NAME solver_threads COMMAND test_solver --gtest_filter=Parallel*)
set_tests_properties(solver_threads PROPERTIES LABELS "solver;threads")
