# A replacement microscope module written only against filogen's documented module contract.
# Builds inside filogen's tree (add_subdirectory) or on its own:
#     cmake -S examples/custom_module -B build-example && cmake --build build-example
cmake_minimum_required(VERSION 3.20)
project(filogen_example_microscope LANGUAGES C CXX)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

find_package(HDF5 REQUIRED COMPONENTS C)
find_package(TIFF REQUIRED)

add_executable(filogen-example-microscope simple_microscope.cpp)
target_compile_features(filogen-example-microscope PRIVATE cxx_std_17)
target_include_directories(filogen-example-microscope SYSTEM PRIVATE ${HDF5_C_INCLUDE_DIRS} ${HDF5_INCLUDE_DIRS})
target_link_libraries(filogen-example-microscope PRIVATE ${HDF5_C_LIBRARIES} TIFF::TIFF)
