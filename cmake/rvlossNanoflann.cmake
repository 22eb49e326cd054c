# nanoflann, the one dependency whose versions differ most between users' systems.
# Supported: 1.4.3 (Debian 12; its CMake package says 1.4.2) to 1.12.1. The range is
# [RVLOSS_NANOFLANN_MIN, RVLOSS_NANOFLANN_BELOW): any 1.12.x is accepted.
#   - default: find_package(nanoflann) in that range (-Dnanoflann_DIR=<folder of
#     nanoflannConfig.cmake> picks another install, e.g. vcpkg's or conan's);
#   - a nanoflann::nanoflann target defined before rvloss (e.g. nanoflann added as a
#     subdirectory) is used as it is;
#   - RVLOSS_NANOFLANN_INCLUDE_DIR=<folder with nanoflann.hpp>: that header instead, for a
#     checkout without a CMake package (the compatibility tests use the headers in
#     ../shared/third_party this way).
set(RVLOSS_NANOFLANN_MIN 1.4)
set(RVLOSS_NANOFLANN_BELOW 1.13)
set(RVLOSS_NANOFLANN_INCLUDE_DIR "" CACHE PATH
    "Folder with a nanoflann.hpp to use instead of find_package(nanoflann)")

# The version a nanoflann.hpp declares (NANOFLANN_VERSION: 0xMmP up to 1.5, 0xMMmmPP later).
function(rvloss_nanoflann_header_version header out)
  file(STRINGS "${header}" line REGEX "^#define NANOFLANN_VERSION 0x[0-9A-Fa-f]+")
  if(NOT line)
    message(FATAL_ERROR "rvloss: no NANOFLANN_VERSION in ${header}")
  endif()
  string(REGEX REPLACE ".*0x([0-9A-Fa-f]+).*" "\\1" hex "${line}")
  math(EXPR v "0x${hex}")
  string(LENGTH "${hex}" digits)
  if(digits LESS_EQUAL 3)
    math(EXPR major "${v} >> 8")
    math(EXPR minor "(${v} >> 4) & 15")
    math(EXPR patch "${v} & 15")
  else()
    math(EXPR major "${v} >> 16")
    math(EXPR minor "(${v} >> 8) & 255")
    math(EXPR patch "${v} & 255")
  endif()
  set(${out} "${major}.${minor}.${patch}" PARENT_SCOPE)
endfunction()

if(RVLOSS_NANOFLANN_INCLUDE_DIR)
  if(NOT EXISTS "${RVLOSS_NANOFLANN_INCLUDE_DIR}/nanoflann.hpp")
    message(FATAL_ERROR "rvloss: RVLOSS_NANOFLANN_INCLUDE_DIR (${RVLOSS_NANOFLANN_INCLUDE_DIR}) "
                        "has no nanoflann.hpp")
  endif()
  rvloss_nanoflann_header_version("${RVLOSS_NANOFLANN_INCLUDE_DIR}/nanoflann.hpp" nanoflann_VERSION)
  if(nanoflann_VERSION VERSION_LESS RVLOSS_NANOFLANN_MIN
     OR NOT nanoflann_VERSION VERSION_LESS RVLOSS_NANOFLANN_BELOW)
    message(FATAL_ERROR "rvloss: nanoflann ${nanoflann_VERSION} in ${RVLOSS_NANOFLANN_INCLUDE_DIR} "
                        "is outside the supported range ${RVLOSS_NANOFLANN_MIN}...<${RVLOSS_NANOFLANN_BELOW}")
  endif()
  if(TARGET nanoflann::nanoflann)
    message(FATAL_ERROR "rvloss: RVLOSS_NANOFLANN_INCLUDE_DIR is set but nanoflann::nanoflann "
                        "is already defined")
  endif()
  add_library(nanoflann::nanoflann INTERFACE IMPORTED)
  set_target_properties(nanoflann::nanoflann PROPERTIES
                        INTERFACE_INCLUDE_DIRECTORIES "${RVLOSS_NANOFLANN_INCLUDE_DIR}")
  message(STATUS "rvloss: nanoflann ${nanoflann_VERSION} from ${RVLOSS_NANOFLANN_INCLUDE_DIR}")
elseif(NOT TARGET nanoflann::nanoflann)
  find_package(nanoflann ${RVLOSS_NANOFLANN_MIN}...<${RVLOSS_NANOFLANN_BELOW} REQUIRED)
endif()
