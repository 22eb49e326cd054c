# Examples build against the rvloss::tools target only (the loss and its tools): from the parent
# project, or from an installed package when this folder is configured on its own.
cmake_minimum_required(VERSION 3.21)
if(PROJECT_IS_TOP_LEVEL OR NOT DEFINED PROJECT_NAME)
  project(rvloss_examples LANGUAGES CXX)
endif()
if(NOT TARGET rvloss::tools)
  find_package(rvloss REQUIRED COMPONENTS tools)
endif()

find_package(CLI11 CONFIG REQUIRED)  # the command lines (Debian: libcli11-dev)
foreach(tool demo train)
  add_executable(rvloss_${tool} ${tool}/main.cpp)
  target_link_libraries(rvloss_${tool} PRIVATE rvloss::tools CLI11::CLI11)
  if(COMMAND rvloss_warnings)
    rvloss_warnings(rvloss_${tool})
  endif()
endforeach()
if(RVLOSS_BUILD_TESTS)
  # A newcomer's first run: --help prints the options with their defaults and exits 0; the
  # demo's table says what its numbers are; on av2-demo it points at the static-error analysis.
  set(expect ${CMAKE_CURRENT_SOURCE_DIR}/../tests/tools/expect_output.cmake)
  foreach(tool demo train)
    add_test(NAME ${tool}_help
             COMMAND ${CMAKE_COMMAND} "-DCOMMAND=$<TARGET_FILE:rvloss_${tool}>@@--help" -DRC=0
                     "-DMATCH=Usage: rvloss_${tool}@@--num-threads,--threads INT=0[^A-Za-z]+Worker threads@@--max-votes INT="
                     -P ${expect})
    # A bad value: a message naming the option and pointing at --help, exit 2.
    add_test(NAME ${tool}_bad_value
             COMMAND ${CMAKE_COMMAND} "-DCOMMAND=$<TARGET_FILE:rvloss_${tool}>@@--k@@2.5" -DRC=2
                     "-DMATCH=k: expected an integer, got .2.5.@@Run with --help"
                     "-DNO_MATCH=Usage: rvloss_" -P ${expect})
  endforeach()
  add_test(NAME demo_synthetic
           COMMAND ${CMAKE_COMMAND}
                   "-DCOMMAND=$<TARGET_FILE:rvloss_demo>@@--threads@@2@@--png@@${CMAKE_CURRENT_BINARY_DIR}/demo.png"
                   -DRC=0 "-DMATCH=wrote .*demo.png .bird's-eye view@@against the ground truth.*metres, lower is better@@dynamic: the [0-9]+ points whose ground-truth motion is >= 0.05 m/frame@@F0:   the guidance, the predicted flow@@0.7 x ground truth [+] Gaussian noise of 0.08 m@@T0'': the rigid pseudo label@@F0'': the free-form pseudo label"
                   "-DNO_MATCH=docs/results.md" -P ${expect})
  if(RVLOSS_SHARED_DIR AND EXISTS ${RVLOSS_SHARED_DIR}/data/av2-demo/pc0.npy)
    add_test(NAME demo_av2
             COMMAND ${CMAKE_COMMAND}
                     "-DCOMMAND=$<TARGET_FILE:rvloss_demo>@@--data@@${RVLOSS_SHARED_DIR}/data/av2-demo@@--threads@@2"
                     -DRC=0 "-DMATCH=estimate0.npy of the pair@@docs/results.md, section \"Why the static error rises on av2-demo\""
                     -P ${expect})
  endif()
  # 20 Adam steps from zero flow on the default synthetic scene: the loss must fall by half
  # and the dynamic EPE by 60% (observed: 64% and 80%, see docs/training.md).
  add_test(NAME train_loss_decreases
           COMMAND rvloss_train --iterations 20 --threads 2 --check-decrease 0.5 --check-epe 0.6)
endif()
