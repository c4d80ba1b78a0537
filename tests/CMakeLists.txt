# One GoogleTest executable per module folder; each folder's CMakeLists says what it links and
# which stand-in (umockdev, Xvfb, Aravis fake camera) its tests run under.
file(GLOB _fro_test_dirs LIST_DIRECTORIES true CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*)
foreach(_dir IN LISTS _fro_test_dirs)
  if(IS_DIRECTORY ${_dir} AND EXISTS ${_dir}/CMakeLists.txt)
    add_subdirectory(${_dir})
  endif()
endforeach()
