# A service's liveness as a file, for container healthchecks (no DDS inside).
add_library(nanomrac_health STATIC health_file.cpp)
add_library(nanomrac::health ALIAS nanomrac_health)
target_include_directories(nanomrac_health PUBLIC ${PROJECT_SOURCE_DIR}/common)
target_link_libraries(nanomrac_health PUBLIC fmt::fmt)
