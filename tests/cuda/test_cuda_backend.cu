// The CUDA backend's tests built by nvcc (run on the GPU by bench/cuda/gpu_check.sh).
#include "test_cuda_backend.cpp"
