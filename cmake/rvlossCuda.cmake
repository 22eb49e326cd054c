# The optional CUDA backend (include/rvloss/cuda/rvloss.cuh).
#   RVLOSS_CUDA=ON: enables the CUDA language and adds the INTERFACE target rvloss::cuda
#   (rvloss::rvloss + CUDA::cudart + CCCL). The core target rvloss::rvloss never needs CUDA.
option(RVLOSS_CUDA "Add the rvloss::cuda target (the CUDA backend; needs the CUDA toolkit)" OFF)

if(RVLOSS_CUDA)
  enable_language(CUDA)
  find_package(CUDAToolkit REQUIRED)
  find_package(CCCL CONFIG QUIET HINTS "${CUDAToolkit_LIBRARY_DIR}/cmake/cccl")
  add_library(rvloss_cuda INTERFACE)
  add_library(rvloss::cuda ALIAS rvloss_cuda)
  set_target_properties(rvloss_cuda PROPERTIES EXPORT_NAME cuda)
  target_link_libraries(rvloss_cuda INTERFACE rvloss::rvloss CUDA::cudart)
  if(TARGET CCCL::CCCL)
    target_link_libraries(rvloss_cuda INTERFACE CCCL::CCCL)
  endif()
  # The backend uses Eigen on the host only; without this Eigen's own CUDA support warns
  # under nvcc (constexpr host functions called from host-device code).
  target_compile_definitions(rvloss_cuda INTERFACE $<$<COMPILE_LANGUAGE:CUDA>:EIGEN_NO_CUDA>)
  target_compile_features(rvloss_cuda INTERFACE cuda_std_17)
  if(RVLOSS_INSTALL)
    install(TARGETS rvloss_cuda EXPORT rvlossCudaTargets)
    install(EXPORT rvlossCudaTargets NAMESPACE rvloss:: DESTINATION ${RVLOSS_CMAKE_DIR})
  endif()
endif()

# CCCL (Thrust) headers and OpenMP: the backend compiled by the host compiler on Thrust's OMP
# system (tests/cuda, bench/cuda/nn_counters.cpp, the Python test module rvloss._cuda_omp).
# No GPU and no nvcc needed.
find_package(CUDAToolkit QUIET)
find_path(RVLOSS_CCCL_INCLUDE_DIR thrust/version.h
          HINTS ${CUDAToolkit_INCLUDE_DIRS} ENV CUDA_PATH ENV CUDA_HOME
          PATHS /usr/local/cuda /opt/cuda
          PATH_SUFFIXES cccl include/cccl include
          DOC "CCCL (Thrust) headers for the OMP builds of the CUDA backend")
find_package(OpenMP COMPONENTS CXX QUIET)
set(rvloss_cuda_omp_found OFF)
if(RVLOSS_CCCL_INCLUDE_DIR AND OpenMP_CXX_FOUND)
  set(rvloss_cuda_omp_found ON)
endif()
