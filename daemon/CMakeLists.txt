# daemon/: frod (the rig's controller) and froctl (its client). The library holds the protocol,
# server, state machine, jobs, streaming pipeline and controller, and rig_workbench.cpp, which
# drives the modules on a rig assembled by rig/ (fro::rig).
file(GLOB _daemon_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(fro_daemon STATIC ${_daemon_srcs})
target_include_directories(fro_daemon PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(fro_daemon PUBLIC fro::core nlohmann_json::nlohmann_json ${OpenCV_LIBS} Threads::Threads
  PRIVATE fro::rig fro::solver fro::calib fro::display fro::plot)
add_library(fro::daemon ALIAS fro_daemon)

add_executable(frod frod/main.cpp)
target_link_libraries(frod PRIVATE fro::daemon fro::rig)

# froctl's subcommands register themselves, so they are compiled into the executable directly.
file(GLOB _froctl_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/froctl/*.cpp)
add_executable(froctl ${_froctl_srcs})
target_link_libraries(froctl PRIVATE fro::daemon fro::cli fro::plot fro::calib)
