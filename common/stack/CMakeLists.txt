# The machine's registry of DDS domain ids (registry.hpp: a lock file per id) and the stack
# launcher (launcher.hpp: the keeper that starts, reaps and stops a stack's services;
# compose.hpp: the same commands for a stack in Docker). No
# Fast DDS here: the C++ tests' fixture links it beside their own participant.
add_library(nanomrac_stack STATIC registry.cpp launcher.cpp compose.cpp)
add_library(nanomrac::stack ALIAS nanomrac_stack)
target_include_directories(nanomrac_stack PUBLIC ${PROJECT_SOURCE_DIR}/common)
