find_package(doctest REQUIRED)

set(RVLOSS_SHARED_DIR "${PROJECT_SOURCE_DIR}/../shared" CACHE PATH
    "Folder with the project's shared data (spec/, data/av2-demo/)")

add_executable(rvloss_tests
  test_main.cpp
  test_clusters.cpp
  test_compute.cpp
  test_dbscan.cpp
  test_grf.cpp
  test_hdbscan.cpp
  test_kdtree.cpp
  test_loss.cpp
  test_nms.cpp
  test_npy.cpp
  test_parallel.cpp
  test_points.cpp
  test_refine.cpp
  test_synthetic_scene.cpp
  test_votes.cpp)
target_link_libraries(rvloss_tests PRIVATE rvloss::rvloss doctest::doctest)
target_compile_definitions(rvloss_tests PRIVATE RVLOSS_SHARED_DIR="${RVLOSS_SHARED_DIR}")
rvloss_warnings(rvloss_tests)

include(doctest)
doctest_discover_tests(rvloss_tests)

# Parity with the independent numpy + cKDTree implementation of SEMANTICS.md, and of
# rvloss::hdbscan with the Python hdbscan package.
foreach(tool rvloss_dump hdbscan_dump)
  add_executable(${tool} tools/${tool}.cpp)
  target_link_libraries(${tool} PRIVATE rvloss::rvloss)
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

# Downstream use: find_package() on an install, and add_subdirectory() of the source tree.
set(consumer_dir ${CMAKE_CURRENT_BINARY_DIR}/consumer)
add_test(NAME consumer_install
         COMMAND ${CMAKE_COMMAND} --install ${PROJECT_BINARY_DIR} --prefix ${consumer_dir}/prefix)
set_tests_properties(consumer_install PROPERTIES FIXTURES_SETUP rvloss_installed)
add_test(NAME consumer_find_package
         COMMAND ${CMAKE_CTEST_COMMAND} --build-and-test ${CMAKE_CURRENT_SOURCE_DIR}/consumer
                 ${consumer_dir}/package --build-generator ${CMAKE_GENERATOR}
                 --build-options -DRVLOSS_CONSUME=package -DCMAKE_PREFIX_PATH=${consumer_dir}/prefix
                 --test-command ${CMAKE_CTEST_COMMAND} --output-on-failure)
set_tests_properties(consumer_find_package PROPERTIES FIXTURES_REQUIRED rvloss_installed)
add_test(NAME consumer_add_subdirectory
         COMMAND ${CMAKE_CTEST_COMMAND} --build-and-test ${CMAKE_CURRENT_SOURCE_DIR}/consumer
                 ${consumer_dir}/subdirectory --build-generator ${CMAKE_GENERATOR}
                 --build-options -DRVLOSS_CONSUME=subdirectory -DRVLOSS_SOURCE_DIR=${PROJECT_SOURCE_DIR}
                 --test-command ${CMAKE_CTEST_COMMAND} --output-on-failure)
