# Runs a command and checks its exit status and output (ctest's PASS_REGULAR_EXPRESSION ignores
# the exit status):
#   cmake -DCOMMAND="exe@@arg@@..." -DRC=0 -DMATCH="regex@@regex@@..." [-DNO_MATCH="regex@@..."]
#         -P expect_output.cmake
# (items separated by @@: add_test would split a ;-list into arguments). Every MATCH must occur
# in stdout + stderr, no NO_MATCH may.
foreach(var COMMAND MATCH NO_MATCH)
  string(REPLACE "@@" ";" ${var} "${${var}}")
endforeach()
execute_process(COMMAND ${COMMAND} RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
set(all "${out}${err}")
if(NOT rc STREQUAL "${RC}")
  message(FATAL_ERROR "exit status ${rc}, expected ${RC}; output:\n${all}")
endif()
foreach(re IN LISTS MATCH)
  if(NOT all MATCHES "${re}")
    message(FATAL_ERROR "output lacks /${re}/:\n${all}")
  endif()
endforeach()
foreach(re IN LISTS NO_MATCH)
  if(all MATCHES "${re}")
    message(FATAL_ERROR "output has /${re}/:\n${all}")
  endif()
endforeach()
message("${all}")
