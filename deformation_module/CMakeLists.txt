add_library(filogen_deformation STATIC
  beam.cpp coupled_system.cpp deformation.cpp filopodium_model.cpp implicit_euler.cpp loads.cpp
  rotation.cpp sparse_cholesky.cpp tet_body.cpp)
target_link_libraries(filogen_deformation PUBLIC filogen_common Eigen3::Eigen CHOLMOD::CHOLMOD)
add_executable(filogen-deformation main.cpp)
target_link_libraries(filogen-deformation PRIVATE filogen_deformation)
