# nanomrac::control — pure control math. Links Eigen only: no I/O, no DDS, no gRPC.
add_library(nanomrac_control STATIC
  polynomial.cpp
  transfer_function.cpp
  state_space.cpp
  butterworth.cpp
  plant_model.cpp
  mrc_design.cpp
  loop_analysis.cpp
  grid_search.cpp
  mrc_law.cpp
  linear_bs3.cpp
  harmonic_feedforward.cpp
)
add_library(nanomrac::control ALIAS nanomrac_control)
target_include_directories(nanomrac_control PUBLIC ${PROJECT_SOURCE_DIR}/common)
target_link_libraries(nanomrac_control PUBLIC Eigen3::Eigen)
