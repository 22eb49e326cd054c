// backend.cu compiled by the host compiler on Thrust's OMP system (rvloss._cuda_omp).
#include "backend.cu"
