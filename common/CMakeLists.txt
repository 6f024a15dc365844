configure_file(version.h.in "${CMAKE_CURRENT_BINARY_DIR}/include/common/version.h" @ONLY)

add_library(filogen_common STATIC
  atomic_file.cpp build_id.cpp deflate_rle.cpp error.cpp huge_pages.cpp h5.cpp mapped_file.cpp tet_boundary.cpp log.cpp module_contract.cpp parallel.cpp param_types.cpp params.cpp
  progress.cpp quadrature.cpp rng.cpp schema.cpp sha256.cpp text.cpp tiff_io.cpp)
target_include_directories(filogen_common PUBLIC
  "${PROJECT_SOURCE_DIR}" "${CMAKE_CURRENT_BINARY_DIR}/include")
target_include_directories(filogen_common SYSTEM PUBLIC ${HDF5_C_INCLUDE_DIRS} ${HDF5_INCLUDE_DIRS})
target_link_libraries(filogen_common
  PUBLIC fmt::fmt ${HDF5_C_LIBRARIES}
  PRIVATE filogen_schemas ZLIB::ZLIB ${LIBDEFLATE_LIBRARY} tomlplusplus::tomlplusplus CLI11::CLI11 TIFF::TIFF)
target_include_directories(filogen_common SYSTEM PRIVATE ${LIBDEFLATE_INCLUDE_DIR})
