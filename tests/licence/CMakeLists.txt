# Licence checks (THIRD-PARTY.md): libcgp must not use CHOLMOD's GPL-only modules (Supernodal, MatrixOps,
# Modify, GPU) nor NLopt's LGPL luksan algorithms (L-BFGS). check_symbols.py derives the CHOLMOD names from its
# module headers.
find_package(Python3 COMPONENTS Interpreter)
if(NOT Python3_Interpreter_FOUND)
  message(WARNING "Python 3 not found: the licence symbol tests are skipped")
  return()
endif()
get_target_property(_cholmod_inc SuiteSparse::CHOLMOD INTERFACE_INCLUDE_DIRECTORIES)
set(_check ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/check_symbols.py --cholmod-include ${_cholmod_inc})

# What libcgp's objects reference (and would carry).
add_test(NAME licence_no_gpl_symbols COMMAND ${_check} $<TARGET_FILE:cgp>)

# Negative control: an object calling cholmod_l_ssmult must be caught.
add_library(licence_canary OBJECT gpl_canary.c)
target_link_libraries(licence_canary PRIVATE SuiteSparse::CHOLMOD)
add_test(NAME licence_canary_caught
         COMMAND ${_check} --expect-violation cholmod_l_ssmult $<TARGET_OBJECTS:licence_canary>)

# Run time: every GPL-only CHOLMOD function replaced by one that reports the call and exits 86, preloaded into
# the tests that factorise (ASan must be the first library loaded, so not in sanitizer builds).
if(NOT CGP_SANITIZE AND NOT CGP_BUILD_FUZZ)
  add_custom_command(OUTPUT ${CMAKE_CURRENT_BINARY_DIR}/gpl_trap.c
                     COMMAND ${_check} --emit-trap ${CMAKE_CURRENT_BINARY_DIR}/gpl_trap.c
                     DEPENDS check_symbols.py VERBATIM)
  add_library(cgp_gpl_trap SHARED ${CMAKE_CURRENT_BINARY_DIR}/gpl_trap.c)
  set(_trap "LD_PRELOAD=$<TARGET_FILE:cgp_gpl_trap>")
  add_executable(trap_control trap_control.c)
  target_link_libraries(trap_control PRIVATE SuiteSparse::CHOLMOD m)
  add_dependencies(trap_control cgp_gpl_trap)
  add_test(NAME licence_trap_catches_supernodal COMMAND trap_control supernodal)
  set_tests_properties(licence_trap_catches_supernodal PROPERTIES ENVIRONMENT "${_trap}"
                       PASS_REGULAR_EXPRESSION "forbidden CHOLMOD Supernodal [(]GPL-2[+][)] function cholmod_l_super_")
  add_test(NAME licence_trap_simplicial_control COMMAND trap_control simplicial)
  set_tests_properties(licence_trap_simplicial_control PROPERTIES ENVIRONMENT "${_trap}"
                       FAIL_REGULAR_EXPRESSION "forbidden ")
  # NLopt: its L-BFGS must be caught (the trap sees nlopt's internal calls), its SLSQP (the solver's) not
  add_executable(trap_control_nlopt trap_control_nlopt.c)
  target_link_libraries(trap_control_nlopt PRIVATE NLopt::nlopt m)
  add_dependencies(trap_control_nlopt cgp_gpl_trap)
  add_test(NAME licence_trap_catches_nlopt_lbfgs COMMAND trap_control_nlopt lbfgs)
  set_tests_properties(licence_trap_catches_nlopt_lbfgs PROPERTIES ENVIRONMENT "${_trap}"
                       PASS_REGULAR_EXPRESSION "forbidden NLopt luksan [(]LGPL-2.1[+][)] function luksan_plis")
  add_test(NAME licence_trap_nlopt_slsqp_control COMMAND trap_control_nlopt slsqp)
  set_tests_properties(licence_trap_nlopt_slsqp_control PROPERTIES ENVIRONMENT "${_trap}"
                       FAIL_REGULAR_EXPRESSION "forbidden ")
  # test_gp fits GPs (the L-BFGS of gp.c), test_solver runs SLSQP: neither may reach a forbidden function
  foreach(t test_deformer test_editor test_gp test_solver)
    add_test(NAME licence_trap_${t} COMMAND ${t})
    add_dependencies(${t} cgp_gpl_trap)
    set_tests_properties(licence_trap_${t} PROPERTIES ENVIRONMENT "${_trap};OPENBLAS_NUM_THREADS=1"
                         FAIL_REGULAR_EXPRESSION "forbidden ")
  endforeach()
endif()
