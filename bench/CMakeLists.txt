find_package(benchmark REQUIRED)

add_executable(rvloss_bench bench_rvloss.cpp)
target_link_libraries(rvloss_bench PRIVATE rvloss::rvloss benchmark::benchmark)
rvloss_warnings(rvloss_bench)
