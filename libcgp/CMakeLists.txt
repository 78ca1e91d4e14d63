# libcgp: one source file per concept; the public ABI is include/cgp/cgp.h.
# The engine runtime (cgp::runtime, libcgp_runtime) compiles the sources that apply a saved style with
# CGP_RUNTIME=1 (their authoring parts, #if !CGP_RUNTIME, left out): C11 and libm only, no OpenMP. The full
# library compiles the same sources plus the authoring ones, so both run the same functions.
set(CGP_RUNTIME_SOURCES
  src/status.c
  src/alloc.c
  src/validate.c
  src/threads.c
  src/dense.c
  src/gp.c
  src/serial.c
  src/region_model.c
  src/constraints.c
  src/solver.c
  src/deformer.c
  src/face.c
  src/style_file.c
  src/novelty.c
  src/editor.c
  src/rig.c
)

# Code that runs once per asset (loading, checking, set-up) is built for size in the runtime: -Os there keeps
# the library under 200 KB stripped with its unwind tables (engines' crash handlers walk them), while the
# per-frame code (gp, solver, deformer, editor, rig, dense, threads, region_model) stays at -O2. -Os changes no
# result: the same ISO C11 arithmetic, no contraction, no -ffast-math.
set(CGP_RUNTIME_COLD_SOURCES src/status.c src/alloc.c src/validate.c src/serial.c src/constraints.c src/face.c
                             src/style_file.c)
set_source_files_properties(${CGP_RUNTIME_COLD_SOURCES} PROPERTIES
  COMPILE_OPTIONS "$<$<AND:$<CONFIG:Release>,$<BOOL:$<TARGET_PROPERTY:CGP_IS_RUNTIME>>>:-Os>")

# ---- the engine runtime: static (cgp_runtime) and shared (cgp_runtime_shared), both libcgp_runtime.* ----
function(cgp_add_runtime target kind)
  add_library(${target} ${kind} ${CGP_RUNTIME_SOURCES})
  target_include_directories(${target}
    PUBLIC
      $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
      $<BUILD_INTERFACE:${PROJECT_BINARY_DIR}/include>
      $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>
    # src/runtime_omp/omp.h stands in for <omp.h>: one thread, no libgomp
    PRIVATE src/runtime_omp src)
  target_compile_definitions(${target} PRIVATE CGP_BUILDING CGP_RUNTIME=1)
  # -O2 (not Release's -O3) keeps the library under 200 KB stripped; the hot loops are explicit SIMD kernels
  # or `omp simd` loops (-fopenmp-simd honours those without libgomp). Neither changes any result: no
  # -ffast-math, and ISO C11 mode contracts no a*b+c into an FMA, so the bits equal the full library's.
  target_compile_options(${target} PRIVATE $<$<CONFIG:Release>:-O2> -fopenmp-simd)
  target_compile_options(${target} PRIVATE -Werror=implicit-function-declaration -Wall -Wextra -Wshadow
                         -Wno-unused-parameter -Wno-unknown-pragmas
                         # thread counts read only by the (ignored) #pragma omp lines
                         -Wno-unused-variable -Wno-unused-but-set-variable $<$<BOOL:${CGP_WERROR}>:-Werror>)
  set_target_properties(${target} PROPERTIES CGP_IS_RUNTIME ON C_VISIBILITY_PRESET hidden OUTPUT_NAME cgp_runtime
                                             VERSION ${PROJECT_VERSION} SOVERSION ${PROJECT_VERSION_MAJOR})
  target_link_libraries(${target} PRIVATE m)
endfunction()
cgp_add_runtime(cgp_runtime STATIC)
cgp_add_runtime(cgp_runtime_shared SHARED)
target_compile_definitions(cgp_runtime_shared PUBLIC CGP_SHARED)
set_target_properties(cgp_runtime PROPERTIES EXPORT_NAME runtime)            # cgp::runtime when installed
set_target_properties(cgp_runtime_shared PROPERTIES EXPORT_NAME runtime_shared)
add_library(cgp::runtime ALIAS cgp_runtime)
add_library(cgp::runtime_shared ALIAS cgp_runtime_shared)

if(CGP_RUNTIME_ONLY)
  return()
endif()

# ---- the full (authoring) library ----
add_library(cgp ${CGP_RUNTIME_SOURCES}
  src/lbfgs.c  # the GP fit's optimiser (authoring only)
  src/ica.c    # the region model fit's FastICA (authoring only)
  src/weight_model.c # the low-rank weight models' factorisation (authoring only)
)
add_library(cgp::cgp ALIAS cgp)
target_include_directories(cgp
  PUBLIC
    $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
    $<BUILD_INTERFACE:${PROJECT_BINARY_DIR}/include>
    $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>
  PRIVATE src)
target_compile_definitions(cgp PRIVATE CGP_BUILDING)
# NGPL: cholmod.h then declares none of CHOLMOD's GPL-2+ modules (Supernodal, MatrixOps, Modify), so calling
# one of their functions is an implicit declaration, made an error here (THIRD-PARTY.md, tests/licence).
target_compile_definitions(cgp PRIVATE NGPL)
target_compile_options(cgp PRIVATE -Werror=implicit-function-declaration)
if(BUILD_SHARED_LIBS)
  target_compile_definitions(cgp PUBLIC CGP_SHARED)
endif()
set_target_properties(cgp PROPERTIES C_VISIBILITY_PRESET hidden VERSION ${PROJECT_VERSION}
                                     SOVERSION ${PROJECT_VERSION_MAJOR})
# Threads: libcgp's own helper threads (threads.c), enabled where OpenMP is (it defines _OPENMP); a build
# without OpenMP runs every loop on the calling thread or the caller's cgp_parallel_for.
find_package(Threads REQUIRED)
target_link_libraries(cgp PRIVATE SuiteSparse::CHOLMOD NLopt::nlopt LAPACK::LAPACK OpenMP::OpenMP_C Threads::Threads m)
target_compile_options(cgp PRIVATE -Wall -Wextra -Wshadow -Wno-unused-parameter $<$<BOOL:${CGP_WERROR}>:-Werror>)
