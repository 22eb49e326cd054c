cmake_minimum_required(VERSION 3.21)
project(rvloss VERSION 0.1.0 DESCRIPTION "Runoff vote loss for self-supervised LiDAR scene flow"
        LANGUAGES CXX)

option(RVLOSS_BUILD_TESTS "Build rvloss's tests" ${PROJECT_IS_TOP_LEVEL})
option(RVLOSS_BUILD_BENCH "Build rvloss's Google Benchmark suite" ${PROJECT_IS_TOP_LEVEL})
option(RVLOSS_BUILD_EXAMPLES "Build rvloss's examples" ${PROJECT_IS_TOP_LEVEL})
option(RVLOSS_INSTALL "Generate rvloss's install rules" ${PROJECT_IS_TOP_LEVEL})
option(RVLOSS_WERROR "Treat warnings as errors on rvloss's own targets" OFF)
# The Python extension rvloss._core (nanobind): on when scikit-build-core runs CMake (pip install .)
if(DEFINED SKBUILD)
  set(rvloss_python_default ON)
else()
  set(rvloss_python_default OFF)
endif()
option(RVLOSS_PYTHON "Build the Python extension rvloss._core (python/)" ${rvloss_python_default})
option(RVLOSS_BUILD_FUZZERS "Build rvloss's libFuzzer targets (clang only, tests/fuzz)" OFF)

include(GNUInstallDirs)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
include(cmake/rvlossNanoflann.cmake)  # nanoflann 1.4.3 to 1.12.x
find_package(Threads REQUIRED)

add_library(rvloss INTERFACE)
add_library(rvloss::rvloss ALIAS rvloss)
target_include_directories(rvloss INTERFACE $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
                                            $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_compile_features(rvloss INTERFACE cxx_std_17)
target_link_libraries(rvloss INTERFACE Eigen3::Eigen nanoflann::nanoflann Threads::Threads)

# The tools beside the loss (tools/include/rvloss: io/, eval/, viz/, synthetic/), header-only
# too: the examples, tests, benchmarks and Python bindings use them; a consumer of the loss may
# ignore them (find_package(rvloss COMPONENTS tools) asks for them).
add_library(rvloss_tools INTERFACE)
add_library(rvloss::tools ALIAS rvloss_tools)
set_target_properties(rvloss_tools PROPERTIES EXPORT_NAME tools)
target_include_directories(rvloss_tools
                           INTERFACE $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/tools/include>
                                     $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(rvloss_tools INTERFACE rvloss::rvloss)
# io/png.hpp compiles stb_image_write (Debian: libstb-dev) into its users: a header, no library.
find_path(RVLOSS_STB_INCLUDE_DIR stb_image_write.h PATH_SUFFIXES stb)
if(RVLOSS_STB_INCLUDE_DIR)
  target_include_directories(rvloss_tools SYSTEM
                             INTERFACE $<BUILD_INTERFACE:${RVLOSS_STB_INCLUDE_DIR}>)
elseif(RVLOSS_BUILD_TESTS OR RVLOSS_BUILD_EXAMPLES)
  message(FATAL_ERROR "rvloss: stb_image_write.h not found (Debian: libstb-dev); io/png.hpp, "
                      "the tests and the examples need it")
endif()

if(RVLOSS_INSTALL)
  include(CMakePackageConfigHelpers)
  install(DIRECTORY include/rvloss DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
  install(TARGETS rvloss EXPORT rvlossTargets)
  set(RVLOSS_CMAKE_DIR ${CMAKE_INSTALL_DATADIR}/cmake/rvloss)
  install(EXPORT rvlossTargets NAMESPACE rvloss:: DESTINATION ${RVLOSS_CMAKE_DIR})
  install(DIRECTORY tools/include/rvloss DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
  install(TARGETS rvloss_tools EXPORT rvlossToolsTargets)
  install(EXPORT rvlossToolsTargets NAMESPACE rvloss:: DESTINATION ${RVLOSS_CMAKE_DIR})
  configure_package_config_file(cmake/rvlossConfig.cmake.in
                                ${CMAKE_CURRENT_BINARY_DIR}/rvlossConfig.cmake
                                INSTALL_DESTINATION ${RVLOSS_CMAKE_DIR})
  # Header-only: any architecture can use the package.
  write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/rvlossConfigVersion.cmake
                                   COMPATIBILITY SameMinorVersion ARCH_INDEPENDENT)
  install(FILES ${CMAKE_CURRENT_BINARY_DIR}/rvlossConfig.cmake
                ${CMAKE_CURRENT_BINARY_DIR}/rvlossConfigVersion.cmake
          DESTINATION ${RVLOSS_CMAKE_DIR})
endif()

include(cmake/rvlossCuda.cmake)  # RVLOSS_CUDA: the optional rvloss::cuda target

if(RVLOSS_BUILD_TESTS OR RVLOSS_BUILD_BENCH OR RVLOSS_BUILD_EXAMPLES OR RVLOSS_PYTHON OR
   RVLOSS_BUILD_FUZZERS)
  include(cmake/rvlossWarnings.cmake)
endif()
if(RVLOSS_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
elseif(RVLOSS_BUILD_FUZZERS)
  add_subdirectory(tests/fuzz)
endif()
if(RVLOSS_BUILD_BENCH)
  add_subdirectory(bench)
endif()
if(RVLOSS_BUILD_EXAMPLES)
  add_subdirectory(examples)
endif()
if(RVLOSS_PYTHON)
  add_subdirectory(python)
endif()
