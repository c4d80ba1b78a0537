# libFuzzer targets (clang, -DFRO_BUILD_FUZZERS=ON): every fuzz/<name>_fuzz.cpp becomes
# bin/fuzz_<name>. scripts/run-fuzzers.sh runs each for a bounded time from fuzz/corpus/<name>/.
file(GLOB _fro_fuzzers CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_fuzz.cpp)
foreach(_src IN LISTS _fro_fuzzers)
  get_filename_component(_name ${_src} NAME_WE)
  string(REGEX REPLACE "_fuzz$" "" _name ${_name})
  add_executable(fuzz_${_name} ${_src})
  target_compile_options(fuzz_${_name} PRIVATE -fsanitize=fuzzer,address,undefined)
  target_link_options(fuzz_${_name} PRIVATE -fsanitize=fuzzer,address,undefined)
  target_link_libraries(fuzz_${_name} PRIVATE fro::core fro::optics fro::solver fro::display fro::capture
    fro::firmware_host fro::sim fro::calib ${OpenCV_LIBS})
  # The control protocol and rig config parsers live in daemon/ and rig/.
  target_link_libraries(fuzz_${_name} PRIVATE fro::daemon fro::rig)
endforeach()
