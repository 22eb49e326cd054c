# The CUDA backend's benchmarks.
#  - rvloss_cuda_nn_counters: the NN searches' work per compute(), counted on Thrust's OMP system
#    (needs the CCCL headers and OpenMP, no GPU).
#  - with RVLOSS_CUDA: rvloss_cuda_bench, Google Benchmark of the backend on a GPU against the
#    CPU backend (built and run by bench/cuda/gpu_check.sh).
if(rvloss_cuda_omp_found)
  add_executable(rvloss_cuda_nn_counters nn_counters.cpp)
  target_include_directories(rvloss_cuda_nn_counters SYSTEM PRIVATE ${RVLOSS_CCCL_INCLUDE_DIR})
  target_compile_definitions(rvloss_cuda_nn_counters PRIVATE
                             THRUST_DEVICE_SYSTEM=THRUST_DEVICE_SYSTEM_OMP RVLOSS_CUDA_NN_STATS
                             $<$<BOOL:${RVLOSS_SHARED_DIR}>:RVLOSS_SHARED_DIR="${RVLOSS_SHARED_DIR}">)
  target_link_libraries(rvloss_cuda_nn_counters PRIVATE rvloss::tools OpenMP::OpenMP_CXX)
  rvloss_warnings(rvloss_cuda_nn_counters)
endif()

if(RVLOSS_CUDA)
  add_executable(rvloss_cuda_bench bench_cuda.cu)
  target_link_libraries(rvloss_cuda_bench PRIVATE rvloss::cuda rvloss::tools benchmark::benchmark)
  target_compile_options(rvloss_cuda_bench PRIVATE
                         $<$<COMPILE_LANGUAGE:CUDA>:-Xcompiler=-Wall --Werror=all-warnings>)
endif()
