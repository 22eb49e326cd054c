# rvloss._core: nanobind bindings of the header-only library (built by `pip install .`).
find_package(Python 3.8 REQUIRED COMPONENTS Interpreter Development.Module)
if(NOT nanobind_DIR)
  execute_process(COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
                  OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE nanobind_DIR)
endif()
find_package(nanobind CONFIG REQUIRED)

# NOMINSIZE: the build type's optimisation (-O3 in Release) instead of nanobind's default -Os, which
# made the header-only core about 50% slower (bench/python_overhead.py, docs/benchmarks.md).
nanobind_add_module(_core NB_STATIC NOMINSIZE
  src/module.cpp
  src/compute.cpp
  src/refine.cpp
  src/workspace.cpp
  src/clustering.cpp
  src/metrics.cpp
  src/errors.cpp
  src/common.cpp
  src/options.cpp
  src/synthetic.cpp)
target_link_libraries(_core PRIVATE rvloss::tools)
# nanobind's headers are not ours: no project warnings from them.
get_target_property(nanobind_includes nanobind-static INTERFACE_INCLUDE_DIRECTORIES)
set_target_properties(nanobind-static PROPERTIES INTERFACE_SYSTEM_INCLUDE_DIRECTORIES
                                                 "${nanobind_includes}")
rvloss_warnings(_core)

# Type stubs for editors, generated from the built module by nanobind's stubgen.
nanobind_add_stub(_core_stub MODULE _core OUTPUT _core.pyi
                  PYTHON_PATH $<TARGET_FILE_DIR:_core> DEPENDS _core)

install(TARGETS _core LIBRARY DESTINATION rvloss)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/_core.pyi DESTINATION rvloss)

# The CUDA backend's modules (python/src_cuda, docs/cuda.md), one binding source for both:
#  - rvloss._cuda (RVLOSS_CUDA=ON, nvcc): rvloss.torch votes CUDA tensors on the device;
#  - rvloss._cuda_omp (RVLOSS_CUDA_OMP_MODULE=ON): the same bindings over CPU tensors on
#    Thrust's OMP system (the host compiler, no GPU), the test module of python/tests/test_cuda*.py.
set(RVLOSS_CUDA_OMP_MODULE OFF CACHE STRING
    "Build rvloss._cuda_omp, the CUDA module's bindings on Thrust's OMP system (tests): OFF, ON, or AUTO (when the CCCL headers and OpenMP are found)")
set(rvloss_omp_module OFF)
if(RVLOSS_CUDA_OMP_MODULE STREQUAL "AUTO")
  set(rvloss_omp_module ${rvloss_cuda_omp_found})
  if(NOT rvloss_cuda_omp_found)
    message(STATUS "rvloss: skipping rvloss._cuda_omp: no CCCL headers or no OpenMP")
  endif()
elseif(RVLOSS_CUDA_OMP_MODULE)
  set(rvloss_omp_module ON)
endif()
if(rvloss_omp_module)
  if(NOT rvloss_cuda_omp_found)
    message(FATAL_ERROR "RVLOSS_CUDA_OMP_MODULE needs the CCCL headers (RVLOSS_CCCL_INCLUDE_DIR: "
                        "${RVLOSS_CCCL_INCLUDE_DIR}) and OpenMP (found: ${OpenMP_CXX_FOUND})")
  endif()
  nanobind_add_module(_cuda_omp NB_STATIC NOMINSIZE src_cuda/module.cpp src_cuda/backend_omp.cpp)
  target_include_directories(_cuda_omp SYSTEM PRIVATE ${RVLOSS_CCCL_INCLUDE_DIR})
  target_compile_definitions(_cuda_omp PRIVATE RVLOSS_DEVICE_MODULE=_cuda_omp
                                               THRUST_DEVICE_SYSTEM=THRUST_DEVICE_SYSTEM_OMP)
  target_link_libraries(_cuda_omp PRIVATE rvloss::rvloss OpenMP::OpenMP_CXX)
  rvloss_warnings(_cuda_omp)
  install(TARGETS _cuda_omp LIBRARY DESTINATION rvloss)
endif()
if(RVLOSS_CUDA)
  nanobind_add_module(_cuda NB_STATIC NOMINSIZE src_cuda/module.cpp src_cuda/backend.cu)
  target_compile_definitions(_cuda PRIVATE RVLOSS_DEVICE_MODULE=_cuda RVLOSS_DEVICE_MODULE_CUDA)
  target_link_libraries(_cuda PRIVATE rvloss::cuda)
  # The binding source is C++ (the host compiler, the project's warnings); nvcc compiles
  # backend.cu with -Xcompiler -Wall and every nvcc warning an error.
  set(rvloss_cxx_warnings -Wall -Wextra -Wpedantic -Wconversion -Wshadow)
  if(RVLOSS_WERROR)
    list(APPEND rvloss_cxx_warnings -Werror)
  endif()
  target_compile_options(_cuda PRIVATE "$<$<COMPILE_LANGUAGE:CXX>:${rvloss_cxx_warnings}>"
                         $<$<COMPILE_LANGUAGE:CUDA>:-Xcompiler=-Wall --Werror=all-warnings>)
  install(TARGETS _cuda LIBRARY DESTINATION rvloss)
  if(TARGET rvloss_cuda_builds)  # the nvcc builds of scripts/cuda_compile_check.sh
    add_dependencies(rvloss_cuda_builds _cuda)
  endif()
endif()
