add_subdirectory(control)
add_subdirectory(estimation)
add_subdirectory(twin)
add_subdirectory(sim)
