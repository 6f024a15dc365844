add_executable(test_supervisor test_supervisor.cpp)
target_link_libraries(test_supervisor PRIVATE GTest::gtest GTest::gtest_main nlohmann_json::nlohmann_json)
target_include_directories(test_supervisor PRIVATE "${PROJECT_SOURCE_DIR}")
target_compile_definitions(test_supervisor PRIVATE
  FILOGEN_BIN_DIR="${CMAKE_BINARY_DIR}/bin" FILOGEN_TEST_BIN_DIR="${CMAKE_BINARY_DIR}/tests")
set_target_properties(test_supervisor PROPERTIES RUNTIME_OUTPUT_DIRECTORY "${CMAKE_BINARY_DIR}/tests")
add_dependencies(test_supervisor filogen filogen-fake-module filogen-geometry filogen-deformation filogen-texture
                 filogen-microscope)
gtest_discover_tests(test_supervisor PROPERTIES LABELS integration DISCOVERY_TIMEOUT 60)

# Every shipped example parses and validates.
foreach(example quick overexpressing phospho_defective)
  add_test(NAME examples.${example} COMMAND filogen params "${PROJECT_SOURCE_DIR}/examples/${example}.toml")
  set_tests_properties(examples.${example} PROPERTIES LABELS integration)
endforeach()

# End-to-end tests of one module executable, driven through its command line.
function(filogen_module_test name module)
  add_executable(${name} ${name}.cpp)
  target_link_libraries(${name} PRIVATE filogen_common GTest::gtest GTest::gtest_main)
  target_compile_definitions(${name} PRIVATE FILOGEN_BIN_DIR="${CMAKE_BINARY_DIR}/bin")
  set_target_properties(${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY "${CMAKE_BINARY_DIR}/tests")
  add_dependencies(${name} ${module})
  gtest_discover_tests(${name} PROPERTIES LABELS integration DISCOVERY_TIMEOUT 60)
endfunction()
filogen_module_test(test_geometry_module filogen-geometry)
filogen_module_test(test_microscope_module filogen-microscope)
filogen_module_test(test_texture_module filogen-texture)
target_link_libraries(test_texture_module PRIVATE filogen_texture)  # synthetic scenes
filogen_module_test(test_deformation_module filogen-deformation)
add_dependencies(test_deformation_module filogen-geometry)
target_link_libraries(test_deformation_module PRIVATE Eigen3::Eigen)

# Swapping a module, shown: examples/custom_module through [modules] and rerun --binary.
add_executable(test_custom_module test_custom_module.cpp)
target_link_libraries(test_custom_module PRIVATE filogen_common GTest::gtest GTest::gtest_main nlohmann_json::nlohmann_json)
target_include_directories(test_custom_module PRIVATE "${PROJECT_SOURCE_DIR}")
target_compile_definitions(test_custom_module PRIVATE
  FILOGEN_BIN_DIR="${CMAKE_BINARY_DIR}/bin" FILOGEN_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
set_target_properties(test_custom_module PROPERTIES RUNTIME_OUTPUT_DIRECTORY "${CMAKE_BINARY_DIR}/tests")
add_dependencies(test_custom_module filogen filogen-example-microscope filogen-geometry filogen-deformation
                 filogen-texture filogen-microscope)
gtest_discover_tests(test_custom_module PROPERTIES LABELS integration DISCOVERY_TIMEOUT 60)
