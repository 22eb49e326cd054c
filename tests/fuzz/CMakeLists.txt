# Fuzz targets (docs/fuzzing.md). fuzz_seeds (the seed corpora) and, with the tests, fuzz_replay
# (every target's entry function over files) build with any compiler, and ctest replays the
# seeds and the committed regression inputs on every build; the libFuzzer executables
# fuzz_<target> need clang (RVLOSS_BUILD_FUZZERS, scripts/fuzz.sh).
set(rvloss_fuzz_targets npy compute cluster)

add_executable(fuzz_seeds seeds.cpp)
target_link_libraries(fuzz_seeds PRIVATE rvloss::tools)
rvloss_warnings(fuzz_seeds)

if(RVLOSS_BUILD_TESTS)
  set(sources)
  foreach(t ${rvloss_fuzz_targets})
    list(APPEND sources fuzz_${t}.cpp)
  endforeach()
  add_executable(fuzz_replay replay.cpp ${sources})
  target_link_libraries(fuzz_replay PRIVATE rvloss::tools)
  rvloss_warnings(fuzz_replay)
  set(seed_dir ${CMAKE_CURRENT_BINARY_DIR}/seeds)
  add_test(NAME fuzz_seeds COMMAND fuzz_seeds ${seed_dir})
  set_tests_properties(fuzz_seeds PROPERTIES FIXTURES_SETUP rvloss_fuzz_seeds)
  foreach(t ${rvloss_fuzz_targets})
    # Committed inputs that once broke something (scripts/fuzz.sh copies findings there).
    file(GLOB_RECURSE regressions CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/regressions/${t}/*)
    add_test(NAME fuzz_replay_${t} COMMAND fuzz_replay ${t} ${seed_dir}/${t} ${regressions})
    set_tests_properties(fuzz_replay_${t} PROPERTIES FIXTURES_REQUIRED rvloss_fuzz_seeds)
  endforeach()
endif()

if(RVLOSS_BUILD_FUZZERS)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "RVLOSS_BUILD_FUZZERS needs clang (libFuzzer), not ${CMAKE_CXX_COMPILER_ID}")
  endif()
  set(flags -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer)
  foreach(t ${rvloss_fuzz_targets})
    add_executable(fuzz_${t} fuzz_${t}.cpp)
    target_compile_definitions(fuzz_${t} PRIVATE RVLOSS_LIBFUZZER)
    target_compile_options(fuzz_${t} PRIVATE ${flags} -g -O1)
    target_link_options(fuzz_${t} PRIVATE ${flags})
    target_link_libraries(fuzz_${t} PRIVATE rvloss::tools)
    rvloss_warnings(fuzz_${t})
  endforeach()
endif()
