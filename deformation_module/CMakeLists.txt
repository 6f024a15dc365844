add_library(filogen_deformation STATIC
  beam.cpp deformation.cpp implicit_euler.cpp rotation.cpp sparse_cholesky.cpp tet_body.cpp)
target_link_libraries(filogen_deformation PUBLIC filogen_common Eigen3::Eigen CHOLMOD::CHOLMOD)
add_executable(filogen-deformation main.cpp)
target_link_libraries(filogen-deformation PRIVATE filogen_deformation)
