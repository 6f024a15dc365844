# filogen: synthetic 3D time-lapse fluorescence microscopy of motile cells with filopodia.
# SPDX-License-Identifier: GPL-3.0-or-later
cmake_minimum_required(VERSION 3.25)
project(filogen VERSION 0.1.0 LANGUAGES C CXX)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
list(APPEND CMAKE_MODULE_PATH "${CMAKE_CURRENT_SOURCE_DIR}/cmake")

# Every executable lands in one folder, so the supervisor finds its modules next to itself.
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY "${CMAKE_BINARY_DIR}/bin")

option(FILOGEN_BUILD_TESTS "Build the test suite" ON)
option(FILOGEN_BUILD_BENCHMARKS "Build the benchmark programs" ON)

# ---- dependencies (Debian 12 packages, see scripts/install-deps.sh) ----------------------
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(CHOLMOD 3.0 REQUIRED)            # cmake/FindCHOLMOD.cmake (SuiteSparse 5.12)
find_package(FFTW3F 3.3.8 REQUIRED)           # cmake/FindFFTW3F.cmake (float + threads)
# HDF5 is linked statically: Debian's shared libhdf5 pulls in ~40 libraries (curl, krb5, ldap, gnutls)
# for its remote-file drivers, and loading them cost each module process ~30 ms of its ~45 ms
# start-up (perf, `filogen-microscope --version`). The static archive ships in libhdf5-dev and needs
# none of them; --as-needed drops the ones FindHDF5 still lists.
set(HDF5_USE_STATIC_LIBRARIES ON)
find_package(HDF5 1.10 REQUIRED COMPONENTS C)
add_link_options(LINKER:--as-needed)
find_package(ZLIB REQUIRED)  # compresses the images' chunks in parallel (common/h5.cpp)
# libdeflate inflates the images' chunks when they are read (common/h5.cpp, 3-4x faster than zlib)
# and deflates the mostly-signal ones (the camera image) when they are written
find_path(LIBDEFLATE_INCLUDE_DIR libdeflate.h REQUIRED)
find_library(LIBDEFLATE_LIBRARY deflate REQUIRED)
find_package(CGAL 5.4 REQUIRED)
find_package(TIFF 4.2 REQUIRED)
find_package(PNG 1.6 REQUIRED)
find_package(Threads REQUIRED)
find_package(tomlplusplus 3.3 REQUIRED)
find_package(CLI11 2.1 REQUIRED)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(fmt 9 REQUIRED)

add_compile_options($<$<COMPILE_LANGUAGE:CXX>:-Wall> $<$<COMPILE_LANGUAGE:CXX>:-Wextra>)

add_subdirectory(schemas)
add_subdirectory(common)
add_subdirectory(geometry_module)
add_subdirectory(deformation_module)
add_subdirectory(texture_module)
add_subdirectory(microscope)
add_subdirectory(supervisor)
add_subdirectory(examples/custom_module)  # a module written against the contract only

if(FILOGEN_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(FILOGEN_BUILD_BENCHMARKS)
  add_subdirectory(benchmarks)
endif()
