# FindCHOLMOD: SuiteSparse CHOLMOD 3.x (SuiteSparse 5.x on Debian 12 ships no CMake config).
# Defines SuiteSparse::CHOLMOD (and the alias CHOLMOD::CHOLMOD) and CHOLMOD_FOUND, CHOLMOD_VERSION.
# metis is deliberately not listed: the shared libcholmod pulls it in and Debian has no libmetis.so
# without libmetis-dev.
find_path(CHOLMOD_INCLUDE_DIR cholmod.h PATH_SUFFIXES suitesparse)
find_library(CHOLMOD_LIBRARY NAMES cholmod)
find_library(SUITESPARSE_CONFIG_LIBRARY NAMES suitesparseconfig)

# CHOLMOD 3 keeps its version in cholmod_core.h; CHOLMOD 4+ in cholmod.h.
foreach(_hdr cholmod_core.h cholmod.h)
  if(NOT CHOLMOD_VERSION AND CHOLMOD_INCLUDE_DIR AND EXISTS "${CHOLMOD_INCLUDE_DIR}/${_hdr}")
  file(STRINGS "${CHOLMOD_INCLUDE_DIR}/${_hdr}" _cholmod_ver REGEX "#define CHOLMOD_(MAIN|SUB)_VERSION[ \t]+[0-9]+")
  string(REGEX REPLACE ".*MAIN_VERSION[ \t]+([0-9]+).*" "\\1" _maj "${_cholmod_ver}")
  string(REGEX REPLACE ".*SUB_VERSION[ \t]+([0-9]+).*" "\\1" _min "${_cholmod_ver}")
  if(_maj MATCHES "^[0-9]+$" AND _min MATCHES "^[0-9]+$")
    set(CHOLMOD_VERSION "${_maj}.${_min}")
  endif()
  endif()
endforeach()

include(FindPackageHandleStandardArgs)
find_package_handle_standard_args(CHOLMOD
  REQUIRED_VARS CHOLMOD_LIBRARY SUITESPARSE_CONFIG_LIBRARY CHOLMOD_INCLUDE_DIR
  VERSION_VAR CHOLMOD_VERSION)

if(CHOLMOD_FOUND AND NOT TARGET SuiteSparse::CHOLMOD)
  add_library(SuiteSparse::CHOLMOD UNKNOWN IMPORTED)
  set_target_properties(SuiteSparse::CHOLMOD PROPERTIES
    IMPORTED_LOCATION "${CHOLMOD_LIBRARY}"
    INTERFACE_INCLUDE_DIRECTORIES "${CHOLMOD_INCLUDE_DIR}"
    INTERFACE_LINK_LIBRARIES "${SUITESPARSE_CONFIG_LIBRARY}")
  add_library(CHOLMOD::CHOLMOD ALIAS SuiteSparse::CHOLMOD)
endif()
mark_as_advanced(CHOLMOD_INCLUDE_DIR CHOLMOD_LIBRARY SUITESPARSE_CONFIG_LIBRARY)
