# Google Benchmark of the CUDA backend against the CPU backend (needs a GPU to run; built by
# bench/cuda/gpu_check.sh).
add_executable(rvloss_cuda_bench bench_cuda.cu)
target_link_libraries(rvloss_cuda_bench PRIVATE rvloss::cuda rvloss::tools benchmark::benchmark)
target_compile_options(rvloss_cuda_bench PRIVATE
                       $<$<COMPILE_LANGUAGE:CUDA>:-Xcompiler=-Wall --Werror=all-warnings>)
