# nanomrac::ident — measuring the stage (issue 24): excitation signals, the measured frequency
# response and its coherence, the fit of the model of eq. (1) with its higher modes and its
# uncertainty. Pure math: Eigen (and its FFT) only; no I/O, no DDS, no gRPC.
add_library(nanomrac_ident STATIC excitation.cpp frf.cpp fit.cpp)
add_library(nanomrac::ident ALIAS nanomrac_ident)
target_include_directories(nanomrac_ident PUBLIC ${PROJECT_SOURCE_DIR}/common)
target_link_libraries(nanomrac_ident PUBLIC nanomrac::control Eigen3::Eigen)
