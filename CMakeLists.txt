cmake_minimum_required(VERSION 3.20)
project(cgp VERSION 0.1.0 LANGUAGES C)

# Style learning and transferring for facial animation editing (Ma, Le, Deng, SCA 2009).
set(CMAKE_C_STANDARD 11)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)
# The static library is linked into the Python extension, so it must be position independent.
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
list(APPEND CMAKE_MODULE_PATH "${CMAKE_CURRENT_SOURCE_DIR}/cmake")

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(CGP_BUILD_TESTS  "Build the C tests (ctest)"              ${PROJECT_IS_TOP_LEVEL})
option(CGP_BUILD_BENCH  "Build the benchmarks under bench/"      OFF)
option(CGP_BUILD_PYTHON "Build the pybind11 module cgp._cgp"     OFF)
option(CGP_BUILD_FUZZ   "Build libFuzzer targets (needs clang)"  OFF)
option(CGP_SANITIZE     "Build with AddressSanitizer + UBSan"    OFF)
option(CGP_WERROR       "Treat warnings as errors"               OFF)
option(CGP_INSTALL      "Generate the install and export rules"  ${PROJECT_IS_TOP_LEVEL})
# Only the engine runtime (libcgp_runtime: C11 + libm), on a machine without LAPACK, nlopt, CHOLMOD or
# OpenMP: nothing else is configured (make test-runtime).
option(CGP_RUNTIME_ONLY "Configure and build only the engine runtime" OFF)
option(CGP_BUILD_WASM   "Build cgp_runtime.wasm (wasm32-wasi toolchain, runtime only)" OFF)

# OpenBLAS, not Debian's reference BLAS (CHOLMOD's supernodal factorisation is ~5x faster with it).
if(NOT CGP_RUNTIME_ONLY)
set(BLA_VENDOR OpenBLAS)
find_package(LAPACK REQUIRED)
find_package(NLopt 2.7 CONFIG REQUIRED)   # NLopt::nlopt ("nlopt" in lower case fails)
find_package(CHOLMOD REQUIRED)            # cmake/FindCHOLMOD.cmake -> SuiteSparse::CHOLMOD
find_package(OpenMP COMPONENTS C REQUIRED)
endif()

if(CGP_SANITIZE OR CGP_BUILD_FUZZ)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()
if(CGP_BUILD_FUZZ)
  # Coverage instrumentation everywhere; the fuzzer's main() only on the fuzz targets.
  add_compile_options(-fsanitize=fuzzer-no-link)
endif()

configure_file(cmake/cgp_version.h.in "${CMAKE_CURRENT_BINARY_DIR}/include/cgp/cgp_version.h" @ONLY)

add_subdirectory(libcgp)

if(CGP_RUNTIME_ONLY)
  # the runtime's own tests (tests/runtime): symbols, size, and applying styles written by the full library
  if(CGP_BUILD_TESTS)
    enable_testing()
    add_subdirectory(tests/runtime)
  endif()
elseif(CGP_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(CGP_BUILD_FUZZ AND NOT CGP_RUNTIME_ONLY)
  add_subdirectory(tests/fuzz)
endif()
if(CGP_BUILD_BENCH AND NOT CGP_RUNTIME_ONLY)
  add_subdirectory(bench)
endif()
if(CGP_BUILD_PYTHON AND NOT CGP_RUNTIME_ONLY)
  add_subdirectory(bindings)
endif()
if(CGP_BUILD_WASM)
  add_subdirectory(bindings/wasm)
endif()

if(CGP_INSTALL AND NOT SKBUILD)
  include(GNUInstallDirs)
  include(CMakePackageConfigHelpers)
  set(cgp_installed cgp_runtime cgp_runtime_shared)
  if(NOT CGP_RUNTIME_ONLY)
    list(APPEND cgp_installed cgp)
  endif()
  install(TARGETS ${cgp_installed} EXPORT cgpTargets
          ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
          LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
          RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR}
          INCLUDES DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
  install(FILES libcgp/include/cgp/cgp.h libcgp/include/cgp/cgp_runtime.h
                "${CMAKE_CURRENT_BINARY_DIR}/include/cgp/cgp_version.h"
          DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/cgp)
  install(FILES cmake/FindCHOLMOD.cmake DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/cgp)
  install(EXPORT cgpTargets NAMESPACE cgp:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/cgp)
  configure_package_config_file(cmake/cgpConfig.cmake.in "${CMAKE_CURRENT_BINARY_DIR}/cgpConfig.cmake"
                                INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/cgp)
  write_basic_package_version_file("${CMAKE_CURRENT_BINARY_DIR}/cgpConfigVersion.cmake"
                                   COMPATIBILITY SameMajorVersion)
  install(FILES "${CMAKE_CURRENT_BINARY_DIR}/cgpConfig.cmake" "${CMAKE_CURRENT_BINARY_DIR}/cgpConfigVersion.cmake"
          DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/cgp)
endif()
