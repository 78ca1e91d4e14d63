# Benchmarks: each prints one line per case (median, p99) and the peer's figure where one runs in C.
function(cgp_add_bench name)
  add_executable(${name} ${name}.c)
  target_link_libraries(${name} PRIVATE cgp::cgp m)
endfunction()
cgp_add_bench(bench_gp)
cgp_add_bench(bench_gp_predict)  # issue 16: predict of 500 frames at the style model's shape, C alone
cgp_add_bench(bench_region)
cgp_add_bench(bench_solver)
cgp_add_bench(bench_deformer)
cgp_add_bench(bench_editor)
cgp_add_bench(bench_deformer_factor)
cgp_add_bench(bench_rig)
# The native peer of the WebAssembly module: the same runtime library (cgp::runtime), natively.
add_executable(bench_wasm bench_wasm.c)
target_link_libraries(bench_wasm PRIVATE cgp::runtime m)
# The engine runtime against the full library: one source, two binaries (bench/bench_runtime.py runs both).
add_executable(bench_runtime bench_runtime.c)
target_link_libraries(bench_runtime PRIVATE cgp::runtime m)
add_executable(bench_runtime_full bench_runtime.c)
target_compile_definitions(bench_runtime_full PRIVATE CGP_BENCH_FULL)
target_link_libraries(bench_runtime_full PRIVATE cgp::cgp m)
cgp_add_bench(bench_contention)  # issue 16: the deformer's frame beside busy processes
cgp_add_bench(bench_sparse_basis)  # issue 16: a sparsified basis measured against the dense ones (prototype)
# The GP fit's own L-BFGS against nlopt's NLOPT_LD_LBFGS in the same run: built from libcgp's sources (it calls
# gp.c's internal cgp_gp_fit_with) and linked with nlopt itself; a benchmark, never shipped or installed.
get_target_property(_cgp_sources cgp SOURCES)
get_target_property(_cgp_dir cgp SOURCE_DIR)
list(TRANSFORM _cgp_sources PREPEND "${_cgp_dir}/")
add_executable(bench_gp_optimizer bench_gp_optimizer.c ${_cgp_sources})
target_include_directories(bench_gp_optimizer PRIVATE ${_cgp_dir}/src ${_cgp_dir}/include ${PROJECT_BINARY_DIR}/include)
target_compile_definitions(bench_gp_optimizer PRIVATE CGP_BUILDING NGPL)
target_link_libraries(bench_gp_optimizer PRIVATE SuiteSparse::CHOLMOD NLopt::nlopt LAPACK::LAPACK OpenMP::OpenMP_C m)
