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
  src/common.cpp)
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
