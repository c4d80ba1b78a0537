fro_test(sim LIBS fro::sim)
# The trigger test fires the hardware trigger from a second thread: registered once more under the
# "threads" label, which the TSan stage runs (discovered tests get their names only at test time).
add_test(NAME sim_threads COMMAND test_sim --gtest_filter=SimTriggerTest.*)
set_tests_properties(sim_threads PROPERTIES LABELS "sim;threads")
