# libFuzzer targets (clang, -DFRO_BUILD_FUZZERS=ON): every fuzz/<name>_fuzz.cpp becomes
# bin/fuzz_<name>. scripts/run-fuzzers.sh runs each for a bounded time from fuzz/corpus/<name>/.
#
# Each target links only the modules its parser lives in, so the fuzz stage of CI builds core,
# optics, solver and firmware-host, not every module. The control-protocol and rig-config parsers
# live in libraries (fro::daemon, fro::rig) that link every module of the rig; their parser sources
# (which need core/ and optics/ only) are compiled into their fuzz targets instead, which saves the
# fuzz stage a clang build of display, capture, sim, calib, rig and daemon (docs/RELIABILITY.md,
# "CI stages").
set(_fro_fuzz_libs_calibration_file fro::core)
set(_fro_fuzz_libs_control_request fro::core)
set(_fro_fuzz_srcs_control_request ${PROJECT_SOURCE_DIR}/daemon/protocol.cpp ${PROJECT_SOURCE_DIR}/daemon/requests.cpp)
set(_fro_fuzz_libs_rig_config fro::core fro::optics)
set(_fro_fuzz_srcs_rig_config ${PROJECT_SOURCE_DIR}/rig/config.cpp)
set(_fro_fuzz_libs_scene fro::solver fro::core ${OpenCV_LIBS})
set(_fro_fuzz_libs_usb_frame fro::firmware_host fro::core)

file(GLOB _fro_fuzzers CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_fuzz.cpp)
foreach(_src IN LISTS _fro_fuzzers)
  get_filename_component(_name ${_src} NAME_WE)
  string(REGEX REPLACE "_fuzz$" "" _name ${_name})
  add_executable(fuzz_${_name} ${_src} ${_fro_fuzz_srcs_${_name}})
  target_compile_options(fuzz_${_name} PRIVATE -fsanitize=fuzzer,address,undefined)
  target_link_options(fuzz_${_name} PRIVATE -fsanitize=fuzzer,address,undefined)
  if(DEFINED _fro_fuzz_libs_${_name})
    target_link_libraries(fuzz_${_name} PRIVATE ${_fro_fuzz_libs_${_name}})
  else()
    # A new target that has not said what it needs gets every module.
    target_link_libraries(fuzz_${_name} PRIVATE fro::core fro::optics fro::solver fro::display fro::capture
      fro::firmware_host fro::sim fro::calib fro::daemon fro::rig ${OpenCV_LIBS})
  endif()
  target_include_directories(fuzz_${_name} PRIVATE ${PROJECT_SOURCE_DIR})
endforeach()
# Scene image paths resolve in the seed folder wherever the fuzzer is started from.
if(TARGET fuzz_scene)
  target_compile_definitions(fuzz_scene PRIVATE FRO_SCENE_FUZZ_DIR="${PROJECT_SOURCE_DIR}/fuzz/corpus/scene")
endif()
