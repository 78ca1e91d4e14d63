# C tests: one executable per concept, each a ctest.
function(cgp_add_c_test name)
  add_executable(${name} c/${name}.c)
  target_link_libraries(${name} PRIVATE cgp::cgp m)
  target_compile_options(${name} PRIVATE -Wall -Wextra -Wno-unused-function)
  add_test(NAME ${name} COMMAND ${name})
  set_tests_properties(${name} PROPERTIES ENVIRONMENT "OPENBLAS_NUM_THREADS=1")
endfunction()

cgp_add_c_test(test_status)
cgp_add_c_test(test_gp)
cgp_add_c_test(test_lbfgs)
cgp_add_c_test(test_serial)
cgp_add_c_test(test_region)
cgp_add_c_test(test_solver)
cgp_add_c_test(test_deformer)
cgp_add_c_test(test_style)
cgp_add_c_test(test_editor)
cgp_add_c_test(test_rig)
cgp_add_c_test(test_threads)  # issue 16: any executor, same bits
cgp_add_c_test(test_deformer_half)  # issue 16: the float16 basis within its bound
cgp_add_c_test(test_novelty)  # the guard's distance against a plain reference
find_package(Threads REQUIRED)
target_link_libraries(test_threads PRIVATE Threads::Threads)

# The public header, compiled as strict ISO C99 with nothing else.
add_executable(test_api_c99 c/test_api_c99.c)
set_target_properties(test_api_c99 PROPERTIES C_STANDARD 99 C_EXTENSIONS OFF)
target_compile_options(test_api_c99 PRIVATE -Wall -Wextra -Wpedantic -Werror)
target_link_libraries(test_api_c99 PRIVATE cgp::cgp)
add_test(NAME test_api_c99 COMMAND test_api_c99)

# Licence checks: no GPL-only CHOLMOD module referenced (or run) by libcgp.
add_subdirectory(licence)

# Face files, and the editor on a face against the editor on the same rest mesh (bit for bit).
cgp_add_c_test(test_face)
# Writes the style, faces and reference outputs the runtime's tests compare with (make test-runtime).
add_executable(make_runtime_fixture runtime/make_runtime_fixture.c)
target_link_libraries(make_runtime_fixture PRIVATE cgp::cgp m)
target_compile_options(make_runtime_fixture PRIVATE -Wall -Wextra -Wno-unused-function)
# Hostile paths (FIFO, folder) for the file loaders and crafted face files with a re-sealed checksum.
cgp_add_c_test(test_face_hostile)
