# Benchmark programs: they print figures to compare; they are not tests.
add_executable(filogen-bench-growth bench_growth.cpp)
target_link_libraries(filogen-bench-growth PRIVATE filogen_geometry)
target_compile_definitions(filogen-bench-growth PRIVATE FILOGEN_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

add_executable(filogen-bench-microscope bench_microscope.cpp)
target_link_libraries(filogen-bench-microscope PRIVATE filogen_microscope FFTW3F::FFTW3F)
target_compile_definitions(filogen-bench-microscope PRIVATE FILOGEN_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

add_executable(filogen-bench-deformation bench_deformation.cpp)
target_link_libraries(filogen-bench-deformation PRIVATE filogen_deformation filogen_geometry)
target_compile_definitions(filogen-bench-deformation PRIVATE FILOGEN_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_executable(filogen-bench-texture bench_texture.cpp)
target_link_libraries(filogen-bench-texture PRIVATE filogen_texture)
target_compile_definitions(filogen-bench-texture PRIVATE FILOGEN_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
# The chunk coders of the compressed images on a real file (common/h5.cpp's choice).
add_executable(filogen-bench-images bench_images.cpp)
target_link_libraries(filogen-bench-images PRIVATE filogen_common ZLIB::ZLIB ${LIBDEFLATE_LIBRARY})
target_include_directories(filogen-bench-images SYSTEM PRIVATE ${LIBDEFLATE_INCLUDE_DIR})
