find_package(doctest REQUIRED)

set(RVLOSS_SHARED_DIR "${PROJECT_SOURCE_DIR}/../shared" CACHE PATH
    "Folder with the project's shared data (spec/, data/av2-demo/)")

# One binary; the sources mirror include/rvloss/ (tests/<folder>/test_*.cpp), the loss core's at
# the top.
add_executable(rvloss_tests
  test_main.cpp
  test_options_schema.cpp
  test_compute.cpp
  test_refine.cpp
  test_reliability.cpp
  test_workspace.cpp
  ann/test_kdtree.cpp
  ann/test_spatial_order.cpp
  cluster/test_dbscan.cpp
  cluster/test_hdbscan.cpp
  eval/test_metrics.cpp
  io/test_npy.cpp
  io/test_png.cpp
  points/test_points.cpp
  synthetic/test_scene.cpp
  synthetic/test_sequence.cpp
  util/test_parallel.cpp
  util/test_timing.cpp
  viz/test_bev.cpp
  vote/test_clusters.cpp
  vote/test_grf.cpp
  vote/test_loss.cpp
  vote/test_nms.cpp
  vote/test_se2.cpp
  vote/test_selection.cpp
  vote/test_votes.cpp)
target_include_directories(rvloss_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})  # oracle.hpp, ...
target_link_libraries(rvloss_tests PRIVATE rvloss::tools doctest::doctest)
target_compile_definitions(rvloss_tests PRIVATE RVLOSS_SHARED_DIR="${RVLOSS_SHARED_DIR}")
rvloss_warnings(rvloss_tests)

include(doctest)
doctest_discover_tests(rvloss_tests)

# Parity with the independent numpy + cKDTree implementation of SEMANTICS.md, and of
# rvloss::hdbscan with the Python hdbscan package.
foreach(tool rvloss_dump hdbscan_dump)
  add_executable(${tool} tools/${tool}.cpp)
  target_link_libraries(${tool} PRIVATE rvloss::tools)
  rvloss_warnings(${tool})
endforeach()
find_package(Python3 COMPONENTS Interpreter)
if(Python3_FOUND)
  add_test(NAME parity_numpy_reference
           COMMAND Python3::Interpreter ${CMAKE_CURRENT_SOURCE_DIR}/parity/run_parity.py
                   --tool $<TARGET_FILE:rvloss_dump> --shared ${RVLOSS_SHARED_DIR}
                   --work ${CMAKE_CURRENT_BINARY_DIR}/parity)
  add_test(NAME parity_reference_selftest
           COMMAND Python3::Interpreter ${CMAKE_CURRENT_SOURCE_DIR}/parity/reference.py)
  add_test(NAME parity_hdbscan_package
           COMMAND Python3::Interpreter ${PROJECT_SOURCE_DIR}/scripts/hdbscan_parity.py
                   --driver $<TARGET_FILE:hdbscan_dump> --no-timing)
endif()

# rvloss::metrics against the official AV2 evaluator (bucketed-scene-flow-eval); SKIP (77)
# when the package cannot be imported.
# scene_dump, cluster_report, png_frame: experiments/results.py
foreach(tool metrics_dump scene_dump cluster_report png_frame)
  add_executable(${tool} tools/${tool}.cpp)
  target_link_libraries(${tool} PRIVATE rvloss::tools)
  rvloss_warnings(${tool})
endforeach()
# The evaluator runs with numpy 2 (scripts/setup.sh: build/venv-eval), the main venv with numpy 1.
set(RVLOSS_EVAL_PYTHON "" CACHE FILEPATH
    "Python with bucketed-scene-flow-eval for parity_metrics_official (empty: Python3)")
if(RVLOSS_EVAL_PYTHON)
  set(eval_python ${RVLOSS_EVAL_PYTHON})
else()
  set(eval_python Python3::Interpreter)
endif()
if(Python3_FOUND)
  add_test(NAME parity_metrics_official
           COMMAND ${eval_python} ${CMAKE_CURRENT_SOURCE_DIR}/parity/metrics_parity.py
                   --driver $<TARGET_FILE:metrics_dump> --shared ${RVLOSS_SHARED_DIR}
                   --work ${CMAKE_CURRENT_BINARY_DIR}/parity_metrics)
  set_tests_properties(parity_metrics_official PROPERTIES SKIP_RETURN_CODE 77)
endif()

# rvloss::png against Python's zlib (inflate, CRC-32, Adler-32).
add_executable(png_write tools/png_write.cpp)
target_link_libraries(png_write PRIVATE rvloss::tools)
rvloss_warnings(png_write)
if(Python3_FOUND)
  add_test(NAME png_zlib_check
           COMMAND Python3::Interpreter ${CMAKE_CURRENT_SOURCE_DIR}/parity/png_zlib_check.py
                   --tool $<TARGET_FILE:png_write>)
endif()

# Downstream use: find_package() on an install, and add_subdirectory() of the source tree.
# Each run configures the consumers afresh: a cache left by an older rvloss (say, with
# RVLOSS_INSTALL=ON cached) would hide the defaults under test.
set(consumer_dir ${CMAKE_CURRENT_BINARY_DIR}/consumer)
add_test(NAME consumer_fresh COMMAND ${CMAKE_COMMAND} -E rm -rf ${consumer_dir})
set_tests_properties(consumer_fresh PROPERTIES FIXTURES_SETUP consumer_fresh)
add_test(NAME consumer_install
         COMMAND ${CMAKE_COMMAND} --install ${PROJECT_BINARY_DIR} --prefix ${consumer_dir}/prefix)
set_tests_properties(consumer_install PROPERTIES FIXTURES_SETUP rvloss_installed
                                                 FIXTURES_REQUIRED consumer_fresh)
add_test(NAME consumer_find_package
         COMMAND ${CMAKE_CTEST_COMMAND} --build-and-test ${CMAKE_CURRENT_SOURCE_DIR}/consumer
                 ${consumer_dir}/package --build-generator ${CMAKE_GENERATOR}
                 --build-options -DRVLOSS_CONSUME=package -DCMAKE_PREFIX_PATH=${consumer_dir}/prefix
                 --test-command ${CMAKE_CTEST_COMMAND} --output-on-failure)
set_tests_properties(consumer_find_package PROPERTIES FIXTURES_REQUIRED "rvloss_installed;consumer_fresh")
add_test(NAME consumer_add_subdirectory
         COMMAND ${CMAKE_CTEST_COMMAND} --build-and-test ${CMAKE_CURRENT_SOURCE_DIR}/consumer
                 ${consumer_dir}/subdirectory --build-generator ${CMAKE_GENERATOR}
                 --build-options -DRVLOSS_CONSUME=subdirectory -DRVLOSS_SOURCE_DIR=${PROJECT_SOURCE_DIR}
                 --test-command ${CMAKE_CTEST_COMMAND} --output-on-failure)
set_tests_properties(consumer_add_subdirectory PROPERTIES FIXTURES_REQUIRED consumer_fresh)
# The same consumer (its TU includes rvloss/rvloss.hpp) against each nanoflann header in
# ../shared/third_party (1.5.4, 1.12.1), through RVLOSS_NANOFLANN_INCLUDE_DIR.
file(GLOB nanoflann_dirs LIST_DIRECTORIES true "${RVLOSS_SHARED_DIR}/third_party/nanoflann-*")
foreach(dir IN LISTS nanoflann_dirs)
  get_filename_component(name ${dir} NAME)
  add_test(NAME consumer_${name}
           COMMAND ${CMAKE_CTEST_COMMAND} --build-and-test ${CMAKE_CURRENT_SOURCE_DIR}/consumer
                   ${consumer_dir}/${name} --build-generator ${CMAKE_GENERATOR}
                   --build-options -DRVLOSS_CONSUME=subdirectory -DRVLOSS_SOURCE_DIR=${PROJECT_SOURCE_DIR}
                                   -DRVLOSS_NANOFLANN_INCLUDE_DIR=${dir}/include
                   --test-command ${CMAKE_CTEST_COMMAND} --output-on-failure)
  set_tests_properties(consumer_${name} PROPERTIES FIXTURES_REQUIRED consumer_fresh)
endforeach()
if(NOT nanoflann_dirs)
  set(msg "no nanoflann headers in ${RVLOSS_SHARED_DIR}/third_party: skipping consumer_nanoflann-*")
  if("$ENV{CI}" STREQUAL "true")
    message(FATAL_ERROR "rvloss: ${msg}")
  endif()
  message(STATUS "rvloss: ${msg}")
endif()

# The CUDA backend: on Thrust's OMP system (no GPU needed) and, with RVLOSS_CUDA, built by nvcc.
add_subdirectory(cuda)

# Fuzz targets: the seed and regression corpora replayed by every build (tests/fuzz).
# scripts/test.sh --sanitize turns the replay off: scripts/fuzz.sh runs the same inputs under
# ASan + UBSan (clang) as it starts each target.
option(RVLOSS_FUZZ_REPLAY "Replay the fuzz seeds and regression inputs in ctest" ON)
if(RVLOSS_FUZZ_REPLAY)
  add_subdirectory(fuzz)
endif()
