# The machine's registry of DDS domain ids (registry.hpp): no Fast DDS here, a lock file per id.
add_library(nanomrac_stack STATIC registry.cpp)
add_library(nanomrac::stack ALIAS nanomrac_stack)
target_include_directories(nanomrac_stack PUBLIC ${PROJECT_SOURCE_DIR}/common)
