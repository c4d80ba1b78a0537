# Google Benchmark targets: every bench/<name>_bench.cpp becomes bin/bench_<name>, linked with all
# modules. Build with -DFRO_NATIVE=ON for figures that use the machine's full instruction set.
file(GLOB _fro_benches CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_bench.cpp)
foreach(_src IN LISTS _fro_benches)
  get_filename_component(_name ${_src} NAME_WE)
  string(REGEX REPLACE "_bench$" "" _name ${_name})
  add_executable(bench_${_name} ${_src})
  target_link_libraries(bench_${_name} PRIVATE fro::core fro::optics fro::solver fro::display fro::capture
    fro::firmware_host fro::sim fro::calib benchmark::benchmark benchmark::benchmark_main ${OpenCV_LIBS})
endforeach()
