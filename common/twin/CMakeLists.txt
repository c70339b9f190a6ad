# nanomrac::twin — the digital twin of stage + amplifier + sensor + DAQ. Pure: Eigen and
# nanomrac::control only; served over DDS by mrac-plant later.
add_library(nanomrac_twin STATIC hysteresis.cpp twin.cpp surface.cpp stage.cpp)
add_library(nanomrac::twin ALIAS nanomrac_twin)
target_link_libraries(nanomrac_twin PUBLIC nanomrac::control)
