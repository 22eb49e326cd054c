# Examples build against the rvloss::rvloss target only: from the parent project, or from an
# installed package when this folder is configured on its own.
cmake_minimum_required(VERSION 3.21)
if(PROJECT_IS_TOP_LEVEL OR NOT DEFINED PROJECT_NAME)
  project(rvloss_examples LANGUAGES CXX)
endif()
if(NOT TARGET rvloss::rvloss)
  find_package(rvloss REQUIRED)
endif()

add_executable(rvloss_demo demo/main.cpp)
target_link_libraries(rvloss_demo PRIVATE rvloss::rvloss)
if(COMMAND rvloss_warnings)
  rvloss_warnings(rvloss_demo)
endif()
