find_package(doctest REQUIRED)

set(RVLOSS_SHARED_DIR "${PROJECT_SOURCE_DIR}/../shared" CACHE PATH
    "Folder with the project's shared data (spec/, data/av2-demo/)")

add_executable(rvloss_tests
  test_main.cpp
  test_clusters.cpp
  test_compute.cpp
  test_dbscan.cpp
  test_grf.cpp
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
