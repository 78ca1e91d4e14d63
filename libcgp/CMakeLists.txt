# libcgp: one source file per concept; the public ABI is include/cgp/cgp.h.
add_library(cgp
  src/status.c
  src/alloc.c
  src/validate.c
  src/threads.c
  src/gp.c
  src/lbfgs.c
  src/serial.c
  src/region_model.c
  src/constraints.c
  src/solver.c
  src/deformer.c
  src/style_file.c
  src/editor.c
  src/rig.c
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
target_link_libraries(cgp PRIVATE SuiteSparse::CHOLMOD NLopt::nlopt LAPACK::LAPACK OpenMP::OpenMP_C m)
target_compile_options(cgp PRIVATE -Wall -Wextra -Wshadow -Wno-unused-parameter $<$<BOOL:${CGP_WERROR}>:-Werror>)
