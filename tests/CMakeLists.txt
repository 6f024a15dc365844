# Test labels: unit (fast, one library), integration (executables and the supervisor), slow.
find_package(GTest REQUIRED)
include(GoogleTest)

# One test executable per tests/<folder>/test_*.cpp, linked to `library`. Test names ending in
# "Slow" (e.g. TEST(Growth, ExactAgainstMeanFieldSlow)) get the label slow, the others `label`.
function(filogen_add_tests folder library label)
  file(GLOB sources CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/${folder}/test_*.cpp")
  foreach(src ${sources})
    get_filename_component(name ${src} NAME_WE)
    add_executable(${name} ${src})
    target_link_libraries(${name} PRIVATE ${library} GTest::gtest GTest::gtest_main)
    target_compile_definitions(${name} PRIVATE FILOGEN_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
    set_target_properties(${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY "${CMAKE_BINARY_DIR}/tests")
    gtest_discover_tests(${name} TEST_FILTER "-*Slow" PROPERTIES LABELS ${label} DISCOVERY_TIMEOUT 60)
    gtest_discover_tests(${name} TEST_FILTER "*Slow" PROPERTIES LABELS slow DISCOVERY_TIMEOUT 60)
  endforeach()
endfunction()

filogen_add_tests(unit filogen_common unit)
filogen_add_tests(geometry filogen_geometry unit)
filogen_add_tests(microscope filogen_microscope unit)
filogen_add_tests(deformation filogen_deformation unit)
filogen_add_tests(texture filogen_texture unit)
filogen_add_tests(supervisor filogen_supervisor unit)
# test_export also drives the `filogen` command line (a refused export; the real pipeline in *Slow).
target_compile_definitions(test_export PRIVATE FILOGEN_BIN_DIR="${CMAKE_BINARY_DIR}/bin")
add_dependencies(test_export filogen filogen-geometry filogen-deformation filogen-texture filogen-microscope)
# test_deflate_rle decodes its streams with zlib and libdeflate, independently of the encoder.
target_link_libraries(test_deflate_rle PRIVATE ZLIB::ZLIB ${LIBDEFLATE_LIBRARY})
target_include_directories(test_deflate_rle SYSTEM PRIVATE ${LIBDEFLATE_INCLUDE_DIR})
# test_previews reads the PNGs back with libpng.
target_link_libraries(test_previews PRIVATE PNG::PNG)

add_subdirectory(doubles)
target_compile_definitions(test_huge_pages PRIVATE FILOGEN_TESTS_DIR="${CMAKE_BINARY_DIR}/tests")
add_dependencies(test_huge_pages filogen-print-tunables)
add_subdirectory(integration)
add_subdirectory(workflow)
