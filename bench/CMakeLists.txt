find_package(benchmark REQUIRED)

foreach(name rvloss hdbscan)
  add_executable(${name}_bench bench_${name}.cpp)
  target_link_libraries(${name}_bench PRIVATE rvloss::tools benchmark::benchmark)
  rvloss_warnings(${name}_bench)
endforeach()
# Voting variants, policies, NN structures and compute() scaling (docs/benchmarks.md).
add_executable(rvloss_variants_bench bench_variants.cpp)
target_link_libraries(rvloss_variants_bench PRIVATE rvloss::tools benchmark::benchmark)
rvloss_warnings(rvloss_variants_bench)

# The CUDA backend: its NN counters on Thrust's OMP system; with RVLOSS_CUDA, against the CPU
# backend on a GPU (bench/cuda/gpu_check.sh).
add_subdirectory(cuda)
