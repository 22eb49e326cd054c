# Tests of the CUDA backend.
#  - rvloss_cuda_omp_tests: the backend compiled by the host compiler on Thrust's OMP device
#    system, against the CPU backend (needs the CCCL headers of a CUDA toolkit and OpenMP, no
#    GPU and no nvcc).
#  - with RVLOSS_CUDA=ON: rvloss_cuda_tests (the same tests built by nvcc, run on a GPU) and
#    rvloss_cuda_compile_check (every entry point instantiated by nvcc).
set(rvloss_cuda_omp_default ${rvloss_cuda_omp_found})  # cmake/rvlossCuda.cmake
option(RVLOSS_CUDA_OMP_TESTS "Build and run the CUDA backend's tests on Thrust's OMP system"
       ${rvloss_cuda_omp_default})

if(RVLOSS_CUDA_OMP_TESTS)
  if(NOT RVLOSS_CCCL_INCLUDE_DIR OR NOT OpenMP_CXX_FOUND)
    message(FATAL_ERROR "RVLOSS_CUDA_OMP_TESTS needs the CCCL headers (RVLOSS_CCCL_INCLUDE_DIR: "
                        "${RVLOSS_CCCL_INCLUDE_DIR}) and OpenMP (found: ${OpenMP_CXX_FOUND})")
  endif()
  add_executable(rvloss_cuda_omp_tests ../test_main.cpp test_cuda_backend.cpp)
  target_include_directories(rvloss_cuda_omp_tests SYSTEM PRIVATE ${RVLOSS_CCCL_INCLUDE_DIR})
  target_compile_definitions(rvloss_cuda_omp_tests PRIVATE
                             THRUST_DEVICE_SYSTEM=THRUST_DEVICE_SYSTEM_OMP
                             RVLOSS_SHARED_DIR="${RVLOSS_SHARED_DIR}")
  target_link_libraries(rvloss_cuda_omp_tests PRIVATE rvloss::tools doctest::doctest
                                                      OpenMP::OpenMP_CXX)
  rvloss_warnings(rvloss_cuda_omp_tests)
  # Thrust's generic algorithms assign single elements through thrust::reference, which binds
  # references to null system-tag pointers (empty tags, never read: thrust/detail/reference.h).
  # UBSan's `null` check flags that inside Thrust, so it is off for this target; ASan and the
  # other UBSan checks stay on (a real null dereference still faults under ASan).
  if(CMAKE_CXX_FLAGS MATCHES "-fsanitize=[^ ]*undefined")
    target_compile_options(rvloss_cuda_omp_tests PRIVATE -fno-sanitize=null)
  endif()
  # Passive OMP waits: spinning workers starve each other when ctest runs tests in parallel.
  doctest_discover_tests(rvloss_cuda_omp_tests TEST_PREFIX "cuda_omp: "
                         PROPERTIES ENVIRONMENT "OMP_WAIT_POLICY=PASSIVE")
elseif(rvloss_cuda_omp_default)
  message(STATUS "rvloss: the CUDA backend's OMP tests are off (RVLOSS_CUDA_OMP_TESTS=OFF)")
else()
  message(STATUS "rvloss: skipping the CUDA backend's OMP tests: no CCCL headers "
                 "(RVLOSS_CCCL_INCLUDE_DIR: ${RVLOSS_CCCL_INCLUDE_DIR}) or no OpenMP (found: "
                 "${OpenMP_CXX_FOUND}); point RVLOSS_CCCL_INCLUDE_DIR at a CUDA toolkit's "
                 "include/cccl to build them")
endif()

if(RVLOSS_CUDA)
  # nvcc builds: warnings are errors at -Xcompiler -Wall (and nvcc's own warnings).
  set(rvloss_nvcc_strict $<$<COMPILE_LANGUAGE:CUDA>:-Xcompiler=-Wall --Werror=all-warnings>)
  add_executable(rvloss_cuda_compile_check compile_check.cu)
  target_link_libraries(rvloss_cuda_compile_check PRIVATE rvloss::cuda)
  target_compile_options(rvloss_cuda_compile_check PRIVATE ${rvloss_nvcc_strict})

  add_executable(rvloss_cuda_tests ../test_main.cpp test_cuda_backend.cu)
  target_compile_definitions(rvloss_cuda_tests PRIVATE RVLOSS_SHARED_DIR="${RVLOSS_SHARED_DIR}")
  target_link_libraries(rvloss_cuda_tests PRIVATE rvloss::cuda rvloss::tools doctest::doctest)
  target_compile_options(rvloss_cuda_tests PRIVATE ${rvloss_nvcc_strict})
  # Both nvcc builds as one target: make builds the goals of one command line one after the
  # other, the sources of one goal in parallel (scripts/cuda_compile_check.sh).
  add_custom_target(rvloss_cuda_builds)
  add_dependencies(rvloss_cuda_builds rvloss_cuda_compile_check rvloss_cuda_tests)
  # Needs a GPU: registered as a ctest case only on request (bench/cuda/gpu_check.sh).
  option(RVLOSS_CUDA_GPU_TESTS "Register rvloss_cuda_tests with ctest (needs a GPU)" OFF)
  if(RVLOSS_CUDA_GPU_TESTS)
    doctest_discover_tests(rvloss_cuda_tests TEST_PREFIX "cuda_gpu: ")
  endif()
endif()
