# A tiny downstream project. RVLOSS_CONSUME=package: find_package(rvloss) from an install
# (CMAKE_PREFIX_PATH); RVLOSS_CONSUME=subdirectory: add_subdirectory(RVLOSS_SOURCE_DIR).
cmake_minimum_required(VERSION 3.21)
project(rvloss_consumer LANGUAGES CXX)

set(RVLOSS_CONSUME "package" CACHE STRING "package or subdirectory")
if(RVLOSS_CONSUME STREQUAL "subdirectory")
  add_subdirectory(${RVLOSS_SOURCE_DIR} rvloss)
  foreach(target rvloss_tests rvloss_bench rvloss_demo)
    if(TARGET ${target})
      message(FATAL_ERROR "${target} must not be built when rvloss is a subdirectory")
    endif()
  endforeach()
  if(RVLOSS_INSTALL)
    message(FATAL_ERROR "RVLOSS_INSTALL must default to OFF when rvloss is a subdirectory")
  endif()
else()
  find_package(rvloss 0.1 REQUIRED)
endif()

add_executable(consumer main.cpp include_only.cpp)
target_link_libraries(consumer PRIVATE rvloss::rvloss)
enable_testing()
add_test(NAME consumer COMMAND consumer)

# The tools as the installed package's component (rvloss::tools, with stb_image_write found by
# rvlossConfig.cmake).
if(RVLOSS_CONSUME STREQUAL "package")
  find_package(rvloss 0.1 REQUIRED COMPONENTS tools)
  add_executable(consumer_tools tools.cpp)
  target_link_libraries(consumer_tools PRIVATE rvloss::tools)
  add_test(NAME consumer_tools COMMAND consumer_tools ${CMAKE_CURRENT_BINARY_DIR}/consumer)
endif()
