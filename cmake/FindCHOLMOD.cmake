# Finds SuiteSparse CHOLMOD (Debian 12 ships SuiteSparse 5.12 without a CMake config).
# Defines the imported target CHOLMOD::CHOLMOD and CHOLMOD_VERSION.
#
# CHOLMOD, its orderings and OpenBLAS are linked from their static archives when the Debian
# packages ship them (libsuitesparse-dev, libopenblas-dev): the shared libraries' symbol
# relocations cost filogen-deformation ~20 ms of start-up per process (measured with
# `--version`, perf stat: 37 -> 17 ms), once per frame. METIS has only a shared library in Debian; the
# OpenBLAS objects CHOLMOD uses need OpenMP but not libgfortran.
# OpenBLAS is its single-threaded build (libopenblas-serial-dev): the threaded one starts its
# server threads when the program loads, before any call can set their number to one, and they
# spun in sched_yield for the whole of a deformation step (a 0.2 s process: 40 % of its CPU time,
# competing with the module's own threads); the matrices here are too small to gain from them.
find_path(CHOLMOD_INCLUDE_DIR cholmod.h PATH_SUFFIXES suitesparse)
find_library(CHOLMOD_LIBRARY NAMES libcholmod.a cholmod)
find_library(SUITESPARSE_CONFIG_LIBRARY NAMES libsuitesparseconfig.a suitesparseconfig)
set(_cholmod_deps)
if(CHOLMOD_LIBRARY MATCHES "\\.a$")
  foreach(_dep amd colamd camd ccolamd)
    find_library(CHOLMOD_${_dep}_LIBRARY NAMES lib${_dep}.a ${_dep} REQUIRED)
    list(APPEND _cholmod_deps "${CHOLMOD_${_dep}_LIBRARY}")
  endforeach()
  find_library(CHOLMOD_metis_LIBRARY NAMES metis libmetis.so.5 REQUIRED)
  find_library(CHOLMOD_blas_LIBRARY NAMES libopenblas.a openblas PATH_SUFFIXES openblas-serial NO_DEFAULT_PATH
    PATHS /usr/lib/x86_64-linux-gnu /usr/lib/aarch64-linux-gnu /usr/lib REQUIRED)
  find_package(Threads REQUIRED)
  list(APPEND _cholmod_deps "${CHOLMOD_metis_LIBRARY}" "${CHOLMOD_blas_LIBRARY}" gomp Threads::Threads m)
endif()
if(CHOLMOD_INCLUDE_DIR AND EXISTS "${CHOLMOD_INCLUDE_DIR}/cholmod_core.h")
  file(STRINGS "${CHOLMOD_INCLUDE_DIR}/cholmod_core.h" _cm_ver REGEX "#define CHOLMOD_(MAIN|SUB)_VERSION")
  string(REGEX MATCH "MAIN_VERSION +([0-9]+)" _m "${_cm_ver}")
  set(_major ${CMAKE_MATCH_1})
  string(REGEX MATCH "SUB_VERSION +([0-9]+)" _m "${_cm_ver}")
  set(CHOLMOD_VERSION "${_major}.${CMAKE_MATCH_1}")
endif()
include(FindPackageHandleStandardArgs)
find_package_handle_standard_args(CHOLMOD
  REQUIRED_VARS CHOLMOD_LIBRARY CHOLMOD_INCLUDE_DIR SUITESPARSE_CONFIG_LIBRARY
  VERSION_VAR CHOLMOD_VERSION)
if(CHOLMOD_FOUND AND NOT TARGET CHOLMOD::CHOLMOD)
  add_library(CHOLMOD::CHOLMOD UNKNOWN IMPORTED)
  set_target_properties(CHOLMOD::CHOLMOD PROPERTIES
    IMPORTED_LOCATION "${CHOLMOD_LIBRARY}"
    INTERFACE_INCLUDE_DIRECTORIES "${CHOLMOD_INCLUDE_DIR}"
    INTERFACE_LINK_LIBRARIES "${_cholmod_deps};${SUITESPARSE_CONFIG_LIBRARY}")
endif()
