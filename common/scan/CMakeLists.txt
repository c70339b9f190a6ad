# nanomrac::scan — trajectories for the RT loop (trajectory.hpp: moves, rasters with their
# line and pixel events, sines, waveform tables; all axes on one sample clock) and the
# images and figures of merit of a raster scan (image.hpp). Pure math:
# no I/O, no DDS, no gRPC, no Eigen.
add_library(nanomrac_scan STATIC trajectory.cpp image.cpp analysis.cpp)
add_library(nanomrac::scan ALIAS nanomrac_scan)
target_include_directories(nanomrac_scan PUBLIC ${PROJECT_SOURCE_DIR}/common)
