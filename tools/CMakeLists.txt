# tools/: the command-line front ends. cli/ wraps CLI11 in one translation unit; fro/ is the offline
# tool. frod and froctl live in daemon/.
add_library(fro_cli STATIC cli/cli_app.cpp cli/parse.cpp)
target_include_directories(fro_cli PUBLIC ${PROJECT_SOURCE_DIR} PRIVATE ${CLI11_INCLUDE_DIR})
target_link_libraries(fro_cli PUBLIC fro::core nlohmann_json::nlohmann_json)
add_library(fro::cli ALIAS fro_cli)

add_library(fro_plot STATIC plot/plot.cpp)
target_include_directories(fro_plot PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(fro_plot PUBLIC fro::core ${OpenCV_LIBS})
add_library(fro::plot ALIAS fro_plot)

# Every fro/*.cpp is a subcommand that registers itself, so they are compiled into the executable
# directly (a static library would drop the unreferenced registrations).
file(GLOB FRO_TOOL_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/fro/*.cpp)
add_executable(fro ${FRO_TOOL_SOURCES})
target_link_libraries(fro PRIVATE fro::cli fro::plot fro::core fro::optics fro::solver fro::display fro::capture
  fro::firmware_host fro::sim fro::calib ${OpenCV_LIBS})
if(TARGET fro_rig)
  target_link_libraries(fro PRIVATE fro::rig)
endif()
