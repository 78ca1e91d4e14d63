# The engine runtime's tests (CGP_RUNTIME_ONLY=ON; make test-runtime): its binary (dependencies, size,
# exports against cgp_runtime.h) and applying a style and faces written by the full library.
set(CGP_RUNTIME_FIXTURE "" CACHE PATH "Directory written by the full library's make_runtime_fixture")
add_test(NAME runtime_library
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/check_runtime_lib.sh $<TARGET_FILE:cgp_runtime>
                 $<TARGET_FILE:cgp_runtime_shared> ${PROJECT_SOURCE_DIR}/libcgp/include ${PROJECT_BINARY_DIR}/include)
set_tests_properties(runtime_library PROPERTIES ENVIRONMENT "CC=${CMAKE_C_COMPILER}")
add_executable(test_runtime_apply test_runtime_apply.c)
target_link_libraries(test_runtime_apply PRIVATE cgp::runtime m)
target_compile_options(test_runtime_apply PRIVATE -Wall -Wextra -Wno-unused-function)
add_test(NAME test_runtime_apply COMMAND test_runtime_apply ${CGP_RUNTIME_FIXTURE})
set_tests_properties(test_runtime_apply PROPERTIES SKIP_RETURN_CODE 77)
# A thread count acts as 1 in the runtime: no workspace per requested thread.
add_executable(test_runtime_threads test_runtime_threads.c)
target_link_libraries(test_runtime_threads PRIVATE cgp::runtime m)
target_compile_options(test_runtime_threads PRIVATE -Wall -Wextra -Wno-unused-function)
add_test(NAME test_runtime_threads COMMAND test_runtime_threads ${CGP_RUNTIME_FIXTURE})
set_tests_properties(test_runtime_threads PROPERTIES SKIP_RETURN_CODE 77)
